#!/usr/bin/env python3
"""The radial signature of sweeps, read from a running service's JSON endpoints.

    python3 examples/radial_signature.py [--angle ends] [--rules DATA_DIR NAME=VALUE ...] \
        http://127.0.0.1:8080 SWEEP_ID [SWEEP_ID ...]

Cases are grouped by their varied parameters (`params`), over all the sweeps named; one
group per variant. For each group it prints, with 95 % intervals:

- (a) the share of main cracks that start at the base (`bottom_initiated`);
- (b) the correlation of crack angle with the position of the crack's lower end
  (-1 left end .. +1 right end; angles are positive leaning right going up, so a radial
  pattern correlates positively); the share of main cracks in the outer quarters
  (|position| > 0.5) leaning outward by at least 20 deg; the share in the middle half within
  15 deg of vertical;
- (c) the mean number of main cracks per seed, and the water content at the first main
  crack (the highest initiation w of a seed's main cracks).

A crack's angle is the principal axis of its micro-cracks (`angle_deg`), or with
`--angle ends` the line that joins its lowest and highest micro-cracks (`ends_angle_deg`), as
the paper reads its Fig. 11 ("the top and bottom particles of each crack"). Cases computed
before engine 0.3.0 have the second after `mudcrack reanalyse --data DIR`.

With `--rules`, each case's cracks come from `mudcrack analyse` of its result directory in
DATA_DIR (the service's `--data`) with the crack rules changed (`cracks.NAME=VALUE`, for
example `cracks.main_min_rise_diameters=10`; end the list with `--`), instead of the ones the
case was run with. The `mudcrack` binary is taken from $MUDCRACK, else from PATH.

And per group the crack metrics a protocol comparison needs: main cracks, mean |angle|,
initiation w, mean width, bonds broken (micro-cracks plus debonding), as mean and standard
deviation over seeds.

Intervals: cracks of one seed are not independent, so every interval is a percentile
bootstrap over seeds (2,000 resamples of the group's seeds with replacement, a fixed random
seed so that the output repeats). Only the standard library is used.
"""

import json
import math
import os
import random
import statistics
import subprocess
import sys
import urllib.request

RESAMPLES = 2000
# `--rules`: the data directory and the crack rules to analyse with (None: the cases' own).
RULES = None
# How a crack's angle is read: "axis" (the service's) or "ends" (set by --angle).
ANGLE = "axis"


def angle(crack):
    if ANGLE == "ends":
        return crack["ends_angle_deg"]
    return crack["angle_deg"]


def get(url):
    with urllib.request.urlopen(url) as r:
        return json.load(r)


def seeds_of(base, sweep_ids):
    """{variant label: [(seed, case, main cracks)]} over the done cases of the sweeps."""
    groups = {}
    for sid in sweep_ids:
        for case in get(f"{base}/api/sweeps/{sid}/cases"):
            if case["status"] != "done":
                continue
            label = ", ".join(f"{k}={json.dumps(v)}" for k, v in sorted(case["params"].items()))
            label = label or "default"
            if RULES is None:
                cracks = get(f"{base}/api/cases/{case['id']}/cracks")
            else:
                cracks = analysed(case["result_dir"])
            scene = get(f"{base}/api/cases/{case['id']}")["scene"]
            length_mm = scene["sample"]["length_mm"]
            groups.setdefault(label, []).append((case["seed"], case, cracks, length_mm))
    return groups


def analysed(result_dir):
    """The main cracks of a case directory under the `--rules` crack rules."""
    data_dir, sets = RULES
    cmd = [os.environ.get("MUDCRACK", "mudcrack"), "analyse", os.path.join(data_dir, result_dir)]
    for s in sets:
        cmd += ["--set", s]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True).stdout
    return json.loads(out)["cracks"]


def rel_x(crack, length_mm):
    half = length_mm / 2.0
    return (crack["bottom_x_m"] * 1e3 - half) / half


def pearson(pairs):
    if len(pairs) < 3:
        return float("nan")
    xs, ys = zip(*pairs)
    mx, my = statistics.fmean(xs), statistics.fmean(ys)
    sxy = sum((x - mx) * (y - my) for x, y in pairs)
    sxx = sum((x - mx) ** 2 for x in xs)
    syy = sum((y - my) ** 2 for y in ys)
    return sxy / math.sqrt(sxx * syy) if sxx > 0 and syy > 0 else float("nan")


def share(items, keep, hit):
    chosen = [c for c in items if keep(c)]
    return (sum(1 for c in chosen if hit(c)) / len(chosen)) if chosen else float("nan")


def signature(seeds):
    """The statistics of one set of seeds (a list of (seed, case, cracks, length))."""
    cracks = [(c, rel_x(c, l)) for _, _, cs, l in seeds for c in cs]
    firsts = [max(c["initiation_w_pct"] for c in cs) for _, _, cs, _ in seeds if cs]
    return {
        "base": share(cracks, lambda c: True, lambda c: c[0]["bottom_initiated"]),
        "r": pearson([(x, angle(c)) for c, x in cracks]),
        "outer_out": share(
            cracks,
            lambda c: abs(c[1]) > 0.5,
            lambda c: abs(angle(c[0])) >= 20 and math.copysign(1, angle(c[0])) == math.copysign(1, c[1]),
        ),
        "middle_vertical": share(cracks, lambda c: abs(c[1]) <= 0.5, lambda c: abs(angle(c[0])) <= 15),
        "count": statistics.fmean(len(cs) for _, _, cs, _ in seeds),
        "first_w": statistics.fmean(firsts) if firsts else float("nan"),
    }


def interval(seeds, key):
    rng = random.Random(20261216)
    values = []
    for _ in range(RESAMPLES):
        v = signature([rng.choice(seeds) for _ in seeds])[key]
        if not math.isnan(v):
            values.append(v)
    if len(values) < RESAMPLES // 2:
        return (float("nan"), float("nan"))
    values.sort()
    return (values[int(0.025 * len(values))], values[int(0.975 * len(values)) - 1])


def fmt(v, ci, pct=False, digits=2):
    if math.isnan(v):
        return "n/a"
    k = 100.0 if pct else 1.0
    d = 0 if pct else digits
    return f"{k * v:.{d}f} ({k * ci[0]:.{d}f} to {k * ci[1]:.{d}f})"


def metric_row(seeds):
    def col(f):
        vs = [f(case, cs) for _, case, cs, _ in seeds]
        vs = [v for v in vs if v is not None and not math.isnan(v)]
        if not vs:
            return "n/a"
        sd = statistics.stdev(vs) if len(vs) > 1 else 0.0
        return f"{statistics.fmean(vs):.3g} +- {sd:.2g}"

    m = lambda case, k: case["metrics"].get(k)
    return [
        col(lambda case, cs: len(cs)),
        col(lambda case, cs: statistics.fmean(abs(angle(c)) for c in cs) if cs else None),
        col(lambda case, cs: max(c["initiation_w_pct"] for c in cs) if cs else None),
        col(lambda case, cs: m(case, "mean_width_mm")),
        col(lambda case, cs: (m(case, "microcracks_soil_soil") or 0) + (m(case, "debonding") or 0)),
    ]


def main():
    global ANGLE, RULES
    args = sys.argv[1:]
    while args[:1] in (["--angle"], ["--rules"]):
        if args[0] == "--angle":
            ANGLE, args = args[1], args[2:]
            if ANGLE not in ("axis", "ends"):
                sys.exit("--angle is axis or ends")
        else:
            end = args.index("--") if "--" in args else len(args)
            RULES, args = (args[1], args[2:end]), args[end + 1 :]
    if len(args) < 2:
        sys.exit(__doc__)
    base, sweep_ids = args[0].rstrip("/"), args[1:]
    groups = seeds_of(base, sweep_ids)
    print("| variant | seeds | cracks | (a) from the base, % | (b) r(angle, position) | (b) outer quarters outward >= 20 deg, % | (b) middle half within 15 deg, % | (c) main cracks per seed | (c) w at the first main crack, % |")
    print("|---|---|---|---|---|---|---|---|---|")
    for label, seeds in groups.items():
        s = signature(seeds)
        n_cracks = sum(len(cs) for _, _, cs, _ in seeds)
        print(
            f"| {label} | {len(seeds)} | {n_cracks} | {fmt(s['base'], interval(seeds, 'base'), pct=True)} "
            f"| {fmt(s['r'], interval(seeds, 'r'))} | {fmt(s['outer_out'], interval(seeds, 'outer_out'), pct=True)} "
            f"| {fmt(s['middle_vertical'], interval(seeds, 'middle_vertical'), pct=True)} "
            f"| {fmt(s['count'], interval(seeds, 'count'), digits=1)} | {fmt(s['first_w'], interval(seeds, 'first_w'))} |"
        )
    print()
    print("| variant | main cracks | mean abs angle, deg | w at the first main crack, % | mean width, mm | bonds broken |")
    print("|---|---|---|---|---|---|")
    for label, seeds in groups.items():
        print(f"| {label} | " + " | ".join(metric_row(seeds)) + " |")


if __name__ == "__main__":
    main()
