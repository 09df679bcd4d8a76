#!/usr/bin/env python3
"""Prints the sensitivity of a morris or sobol sweep as Markdown tables, one per metric,
factors ranked by mu* (Morris) or ST (Sobol), each with its 95 % bootstrap interval and
whether it rises above the noise floor. Standard library only.

    examples/sensitivity_table.py URL SWEEP [METRIC ...]

    URL     the service, e.g. http://127.0.0.1:8080
    SWEEP   the sweep id
    METRIC  dotted metric names (default: metrics.main_cracks, metrics.mean_width_mm,
            metrics.first_microcrack_w_pct)
"""
import json
import sys
import urllib.parse
import urllib.request

DEFAULT = ["metrics.main_cracks", "metrics.mean_width_mm", "metrics.first_microcrack_w_pct"]


def fmt(x):
    return "–" if x is None else f"{x:.3g}"


def est(e):
    if e is None or e["value"] is None:
        return "–"
    ci = e.get("ci")
    return fmt(e["value"]) + (f" [{fmt(ci[0])}, {fmt(ci[1])}]" if ci else "")


def main():
    if len(sys.argv) < 3:
        sys.exit(__doc__)
    url, sweep = sys.argv[1].rstrip("/"), sys.argv[2]
    metrics = sys.argv[3:] or DEFAULT
    for metric in metrics:
        q = urllib.parse.urlencode({"metric": metric})
        with urllib.request.urlopen(f"{url}/api/sweeps/{sweep}/sensitivity?{q}") as r:
            s = json.load(r)
        m = s["metrics"][0]
        morris = s["mode"] == "morris"
        key = "mu_star" if morris else "st"
        rows = sorted(
            zip(s["factors"], m["factors"]),
            key=lambda fi: -(fi[1][key]["value"] if fi[1][key]["value"] is not None else -1),
        )
        print(f"**{metric}**: {s['cases_done']} of {s['cases']} cases done, "
              f"{m['cases_with_value']} with a value; noise floor {fmt(m['noise_floor'])}\n")
        if morris:
            print("| rank | factor | mu* [95 %] | mu [95 %] | sigma | effects | above noise |")
            print("|---|---|---|---|---|---|---|")
            for i, (f, ix) in enumerate(rows, 1):
                print(f"| {i} | `{f}` | {est(ix['mu_star'])} | {est(ix['mu'])} | "
                      f"{fmt(ix['sigma']['value'])} | {ix['effects']} | {above(ix)} |")
        else:
            print("| rank | factor | ST [95 %] | S1 [95 %] | rows | above noise |")
            print("|---|---|---|---|---|---|")
            for i, (f, ix) in enumerate(rows, 1):
                print(f"| {i} | `{f}` | {est(ix['st'])} | {est(ix['s1'])} | {ix['rows']} | "
                      f"{above(ix)} |")
        print()


def above(ix):
    return {True: "yes", False: "no", None: "–"}[ix["above_noise"]]


if __name__ == "__main__":
    main()
