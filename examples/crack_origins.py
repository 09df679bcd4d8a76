#!/usr/bin/env python3
"""Where the main cracks of sweeps start, read from a running service's JSON endpoints.

    python3 examples/crack_origins.py http://127.0.0.1:8080 SWEEP_ID [SWEEP_ID ...]

The radial signature's figure (a) counts a main crack as bottom-initiated when its first
micro-crack lies in the basal band (`cracks.base_band_diameters`, 2 D by default, D the mean
soil diameter). This prints, per variant (cases grouped by their varied parameters, as in
`radial_signature.py`), how far above the base top the cracks that are not counted so
start, and what the interface under them was doing then:

- the main cracks by the height of their first micro-crack, in diameters D above the base top:
  in the band, up to 1.5 D above it, higher;
- for the cracks starting above the band: the height of their lowest micro-crack (did the
  crack grow down to the base later?), their height fraction, and the water content at
  initiation against the cracks from the band;
- the soil-base bonds broken within 1 mm (in x) of a crack's lower end before the crack's
  first micro-crack, against all that broke there by the end: whether the interface under a
  crack had let go when the crack started.

Only the standard library is used.
"""

import json
import statistics
import sys

from radial_signature import get  # the same JSON fetch, beside this script

NEAR_M = 1e-3


def groups_of(base, sweep_ids):
    """{variant label: [(case, scene, main cracks, micro-cracks)]} over the done cases."""
    groups = {}
    for sid in sweep_ids:
        for case in get(f"{base}/api/sweeps/{sid}/cases"):
            if case["status"] != "done":
                continue
            label = ", ".join(f"{k}={json.dumps(v)}" for k, v in sorted(case["params"].items()))
            cid = case["id"]
            scene = get(f"{base}/api/cases/{cid}")["scene"]
            cracks = get(f"{base}/api/cases/{cid}/cracks")
            micro = get(f"{base}/api/cases/{cid}/microcracks")
            groups.setdefault(label or "default", []).append((case, scene, cracks, micro))
    return groups


def rows(micro):
    """Micro-cracks as dicts, whether the endpoint gives rows or columns."""
    if isinstance(micro, dict):
        if "microcracks" in micro:
            return rows(micro["microcracks"])
        keys = list(micro)
        return [dict(zip(keys, vals)) for vals in zip(*(micro[k] for k in keys))]
    return micro


def describe(label, cases):
    origins = []
    for _case, scene, cracks, micro in cases:
        s = scene["sample"]
        d_m = (s["radius_min_mm"] + s["radius_max_mm"]) * 1e-3  # mean diameter
        band = scene["cracks"]["base_band_diameters"]
        soil_base = [m for m in rows(micro) if m["kind"] == "soil_base"]
        for c in cracks:
            near = [m for m in soil_base if abs(m["x_m"] - c["bottom_x_m"]) < NEAR_M]
            origins.append({
                "from_band": c["bottom_initiated"],
                "start_d": c["initiation_y_m"] / d_m,
                "bottom_d": c["bottom_y_m"] / d_m,
                "band_d": band,
                "height": c["height_fraction"],
                "w": c["initiation_w_pct"],
                "broken_before": sum(m["time_s"] < c["initiation_time_s"] for m in near),
                "broken_by_end": len(near),
            })
    n = len(origins)
    if n == 0:
        print(f"{label}: {len(cases)} cases, 0 main cracks")
        return
    band = origins[0]["band_d"]
    above = [o for o in origins if not o["from_band"]]
    close = [o for o in above if o["start_d"] <= band + 1.5]
    print(f"{label}: {len(cases)} cases, {n} main cracks")
    print(f"  first micro-crack in the band (<= {band:g} D): {n - len(above)} ({100 * (n - len(above)) / n:.0f} %)")
    print(f"  up to 1.5 D above the band: {len(close)}; higher: {len(above) - len(close)}")
    if above:
        starts = sorted(round(o["start_d"], 1) for o in above)
        print(f"  start of those above, D: {starts}")
        reach = sum(o["bottom_d"] <= band for o in above)
        print(f"  of them, lowest micro-crack in the band by the end: {reach} of {len(above)}")
    for name, g in (("from the band", [o for o in origins if o["from_band"]]), ("above it", above)):
        if not g:
            continue
        print(
            f"  {name}: mean height fraction {statistics.mean(o['height'] for o in g):.2f}, "
            f"initiation w {statistics.mean(o['w'] for o in g):.2f} %, soil-base bonds broken "
            f"within 1 mm before it started {sum(o['broken_before'] for o in g)} of "
            f"{sum(o['broken_by_end'] for o in g)} by the end"
        )


def main():
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    base = sys.argv[1].rstrip("/")
    for label, cases in sorted(groups_of(base, sys.argv[2:]).items()):
        describe(label, cases)


if __name__ == "__main__":
    main()
