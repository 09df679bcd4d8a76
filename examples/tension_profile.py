#!/usr/bin/env python3
"""The horizontal stress of a drying bar by height, at each snapshot: where the tension peaks.

    python3 examples/tension_profile.py CASE_DIR [LAYERS]

CASE_DIR is a case's result directory (`mudcrack run --out DIR`, or DATA/cases/ID of the
service); it needs `snapshots.parquet` and `snapshot_links.parquet` (pyarrow reads them).
Choose the snapshots with `numerics.snapshot_w_pct`, e.g. just before the first break.

For every snapshot it prints sigma_xx, in kPa, in layers one mean soil diameter D thick,
counted from the base top (the highest point of the fixed particles) upwards, LAYERS of them
(default 12); the first column holds the links whose midpoint lies below the base top (the
soil-base links). Two rows: the middle half of the bar's length and the outer quarters.

sigma_xx of a layer is the Love-Weber sum over the links whose midpoint lies in it,
sum(f_x l_x) / area, with f the link's normal force (tension positive; the shear force is
left out), l the vector between the two particles' centres, and area the layer's thickness
times the length of the region, for a unit thickness (the engine's 2D convention, t = 1 m).

Four more rows, of the middle half, say what a layer's sigma_xx is made of, from its
horizontal bonds (intact soil-soil bonds within 30 deg of horizontal): how many there are
(h-bonds), their mean surface gap in um (h-gap; negative is an overlap, which a bond made
closed keeps as compression: docs/MODEL.md, the bond's reference gap), their mean normal
force in N (h-force) and how much their gap has opened since the first snapshot, in um
(h-open; 2 dR per bond where the soil cannot contract, dR the radii's shrinkage).

The first snapshot, at the start of drying, is taken before the first step has computed any
force: its forces (sigma_xx, h-force) read 0, though the closed bonds already carry the
deposition's compression (h-gap shows it).
"""

import collections
import sys

import pyarrow.parquet as pq


def read(case_dir):
    parts = pq.read_table(f"{case_dir}/snapshots.parquet").to_pylist()
    links = pq.read_table(f"{case_dir}/snapshot_links.parquet").to_pylist()
    by_w = collections.defaultdict(dict)
    for p in parts:
        by_w[p["w_pct"]][p["id"]] = p
    links_by_w = collections.defaultdict(list)
    for link in links:
        links_by_w[link["w_pct"]].append(link)
    return by_w, links_by_w


def is_horizontal_bond(link, ly, dist):
    """An intact soil-soil bond within 30 deg of horizontal (|sin| < 0.5)."""
    return link["kind"] == "soil_soil" and link["state"] == "bonded" and abs(ly) < 0.5 * dist


def profile(parts, links, layers, first_gaps=None):
    """{region: [sigma_xx in Pa for the links below the base top, then layer 0 .. layers-1]},
    and the rows of the middle half's horizontal bonds (see the module's text); `first_gaps`
    maps a link (i, j) to its gap at the first snapshot."""
    soil = [p for p in parts.values() if not p["fixed"]]
    d = 2.0 * sum(p["radius_m"] for p in soil) / len(soil)
    # The base row's top; a flat base (rb = 0) has no fixed particle: its wall lies at y = 0.
    base_row = [p for p in parts.values() if p["fixed"]]
    base_top = max((p["y_m"] + p["radius_m"] for p in base_row), default=0.0)
    x0 = min(p["x_m"] - p["radius_m"] for p in soil)
    length = max(p["x_m"] + p["radius_m"] for p in soil) - x0
    sums = collections.defaultdict(float)
    bonds = collections.defaultdict(list)  # layer -> [(gap, force, opened)]
    for link in links:
        if link["kind"] == "soil_base" and not base_row:
            # On a flat base, j is the wall's index, not a particle's. The wall's links are
            # vertical (the wall is the plane y = 0), so they add nothing to sigma_xx.
            continue
        a, b = parts[link["i"]], parts[link["j"]]
        lx, ly = b["x_m"] - a["x_m"], b["y_m"] - a["y_m"]
        dist = (lx * lx + ly * ly) ** 0.5
        if dist == 0.0:
            continue
        height = 0.5 * (a["y_m"] + b["y_m"]) - base_top
        layer = -1 if height < 0.0 else int(height // d)
        if layer >= layers:
            continue
        along = (0.5 * (a["x_m"] + b["x_m"]) - x0) / length
        region = "middle" if 0.25 <= along <= 0.75 else "edges"
        fx = link["normal_force_n"] * lx / dist
        sums[(region, layer)] += fx * lx
        if region == "middle" and layer >= 0 and is_horizontal_bond(link, ly, dist):
            first = (first_gaps or {}).get((link["i"], link["j"]), link["gap_m"])
            bonds[layer].append((link["gap_m"], link["normal_force_n"], link["gap_m"] - first))
    area = 0.5 * length * d  # each region is half the length
    stress = {
        region: [sums[(region, k)] / area for k in range(-1, layers)]
        for region in ("middle", "edges")
    }

    def mean(k, col):
        return sum(b[col] for b in bonds[k]) / len(bonds[k]) if bonds[k] else float("nan")

    fabric = {
        "h-bonds": [len(bonds[k]) for k in range(layers)],
        "h-gap": [mean(k, 0) * 1e6 for k in range(layers)],
        "h-force": [mean(k, 1) for k in range(layers)],
        "h-open": [mean(k, 2) * 1e6 for k in range(layers)],
    }
    return d, stress, fabric


def main():
    if len(sys.argv) not in (2, 3):
        sys.exit(__doc__)
    layers = int(sys.argv[2]) if len(sys.argv) == 3 else 12
    parts_by_w, links_by_w = read(sys.argv[1])
    first_w = max(parts_by_w)
    first_gaps = {(link["i"], link["j"]): link["gap_m"] for link in links_by_w[first_w]}
    for w in sorted(parts_by_w, reverse=True):
        d, rows, fabric = profile(parts_by_w[w], links_by_w[w], layers, first_gaps)
        print(f"w = {w:.2f} %: sigma_xx, kPa, by layer of D = {d * 1e3:.3f} mm above the base top")
        print("  layer   " + " ".join(f"{k:>6}" for k in ["base"] + list(range(layers))))
        for region, values in rows.items():
            print(f"  {region:<7} " + " ".join(f"{v / 1e3:6.2f}" for v in values))
        print("  horizontal bonds of the middle half, by layer:")
        print(f"  {'h-bonds':<14}" + " ".join(f"{v:6d}" for v in fabric["h-bonds"]))
        for name in ("h-gap", "h-force", "h-open"):
            print(f"  {name:<14}" + " ".join(f"{v:6.2f}" for v in fabric[name]))


if __name__ == "__main__":
    main()
