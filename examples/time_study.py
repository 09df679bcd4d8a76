#!/usr/bin/env python3
"""Times a study as a user runs it: a fresh `mudcrack serve` on an empty data directory (so
the packings are deposited too), the spec submitted over HTTP, and the wall time from the
submission to the sweep's end. This is how issue 34's bar is measured ("the 5-seed baseline
study through the service, from an empty data directory"), so every session measures it the
same way.

    examples/time_study.py [--bin PATH] [--small] [--set KEY=VALUE]... [--replicates N]
                           [--data DIR] [--serve-arg ARG]... [--json FILE] [--timeout S]
                           [SPEC]

    SPEC            the study (default examples/studies/baseline.json)
    --bin PATH      the mudcrack binary (default target/release/mudcrack of this checkout,
                    else `mudcrack` on PATH)
    --small         the small scene of `examples/reproduce.sh --small` and 2 replicates: to
                    test the chain in seconds; the time then says nothing about the bar
    --set K=V       a scene override put first in the spec's "base" (repeatable; JSON values);
                    a key the spec's own "base" sets keeps the spec's value, as in
                    reproduce.sh
    --replicates N  replace the spec's replicates
    --timeout S     give up (exit 2) after S seconds of waiting (default: wait for ever)
    --data DIR      use (and keep) this data directory; it must be empty or absent.
                    Default: a temporary one, removed afterwards
    --serve-arg A   one more argument of `mudcrack serve` (repeatable), e.g.
                    --serve-arg=--workers --serve-arg=2
    --json FILE     also write the measurement as JSON

Prints one row per case (its wall time, threads, steps, speed, whether its packing was
reused, its main cracks) and the study's wall time. Exits 1 if a case failed. Needs only
Python's standard library. Run nothing else CPU-heavy meanwhile: on two cores a build beside
the study doubles its time.
"""

import argparse
import json
import os
import platform
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import urllib.error
import urllib.request
from pathlib import Path

HERE = Path(__file__).resolve().parent
REPO = HERE.parent

# The scene overrides and replicates of `examples/reproduce.sh --small`.
SMALL_BASE = {
    "sample.length_mm": 10,
    "sample.height_mm": 3,
    "numerics.drying_speedup": 10,
}
SMALL_REPLICATES = 2


def parse_args(argv):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("spec", nargs="?", default=str(HERE / "studies" / "baseline.json"))
    p.add_argument("--bin", dest="binary")
    p.add_argument("--small", action="store_true")
    p.add_argument("--set", dest="sets", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--replicates", type=int)
    p.add_argument("--data")
    p.add_argument("--serve-arg", dest="serve_args", action="append", default=[])
    p.add_argument("--json", dest="json_out")
    p.add_argument("--timeout", type=float)
    return p.parse_args(argv)


def binary(given):
    if given:
        return given
    built = REPO / "target" / "release" / "mudcrack"
    if built.is_file():
        return str(built)
    found = shutil.which("mudcrack")
    if not found:
        sys.exit("no mudcrack binary: build it (cargo build --release) or pass --bin")
    return found


def override(text):
    key, sep, value = text.partition("=")
    if not sep or not key:
        sys.exit(f"--set {text!r}: expected KEY=VALUE")
    try:
        return key, json.loads(value)
    except json.JSONDecodeError:
        return key, value


def the_spec(args):
    spec = json.loads(Path(args.spec).read_text())
    overrides = dict(SMALL_BASE) if args.small else {}
    overrides.update(override(s) for s in args.sets)
    # The overrides go first, so the study's own settings win (as in reproduce.sh).
    spec["base"] = {**overrides, **spec.get("base", {})}
    replicates = args.replicates
    if replicates is None and args.small:
        replicates = SMALL_REPLICATES
    if replicates is not None:
        spec["replicates"] = replicates
    if args.small:
        spec["name"] = "[small] " + spec.get("name", "")
    return spec


def request(url, body=None):
    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(url, data=data, headers={"content-type": "application/json"})
    try:
        with urllib.request.urlopen(req, timeout=60) as r:
            return json.load(r)
    except urllib.error.HTTPError as e:
        # The service names the field it refuses in its JSON body.
        sys.exit(f"{req.get_method()} {url}: HTTP {e.code}: {e.read().decode(errors='replace')}")


def cpu():
    """The CPU's model name and its AVX-512 extensions (the note of issue 34 names both)."""
    model, avx512 = None, set()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name") and model is None:
                model = line.split(":", 1)[1].strip()
            if line.startswith("flags"):
                avx512 |= {f for f in line.split() if f.startswith("avx512")}
    except OSError:
        pass
    return model or platform.processor() or "unknown CPU", sorted(avx512)


def main(argv):
    args = parse_args(argv)
    spec = the_spec(args)
    exe = binary(args.binary)
    if args.data:
        data = Path(args.data)
        if data.exists() and not data.is_dir():
            sys.exit(f"--data {data}: not a directory")
        if data.exists() and any(data.iterdir()):
            sys.exit(f"--data {data}: not empty (the measurement starts from an empty one)")
        keep = True
    else:
        data = Path(tempfile.mkdtemp(prefix="mudcrack-time-study."))
        keep = False
    cmd = [exe, "serve", "--data", str(data), "--bind", "127.0.0.1:0", *args.serve_args]
    env = dict(os.environ, RUST_LOG=os.environ.get("RUST_LOG", "warn"))
    # A SIGTERM to this script stops the service too (through the `finally` below).
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    service = subprocess.Popen(cmd, stdout=subprocess.PIPE, env=env, text=True)
    try:
        first = service.stdout.readline().strip()
        if not first.startswith("listening on "):
            sys.exit(f"mudcrack serve did not start: {first!r}")
        url = "http://" + first.removeprefix("listening on ")
        health = request(url + "/api/health")

        t0 = time.monotonic()
        sweep = request(url + "/api/sweeps", spec)
        sid = sweep["id"]
        while not sweep.get("finished"):
            if args.timeout is not None and time.monotonic() - t0 > args.timeout:
                print(f"gave up after {args.timeout:.0f} s: {sweep}", file=sys.stderr)
                return 2
            time.sleep(0.25)
            sweep = request(f"{url}/api/sweeps/{sid}")
        wall = time.monotonic() - t0
        cases = request(f"{url}/api/sweeps/{sid}/cases")
    finally:
        try:
            service.send_signal(signal.SIGTERM)
            try:
                service.wait(timeout=60)
            except subprocess.TimeoutExpired:
                service.kill()
                service.wait()
        finally:
            if not keep:
                shutil.rmtree(data, ignore_errors=True)

    model, avx512 = cpu()
    rows = []
    for c in cases:
        cost, metrics = c.get("cost") or {}, c.get("metrics") or {}
        rows.append(
            {
                "id": c["id"],
                "seed": c["seed"],
                "status": c["status"],
                "threads": cost.get("threads"),
                "wall_seconds": cost.get("wall_seconds"),
                "steps": cost.get("steps"),
                "particle_steps_per_s": cost.get("particle_steps_per_s"),
                "packing_reused": cost.get("packing_reused"),
                "main_cracks": metrics.get("main_cracks"),
            }
        )
    result = {
        "study": spec.get("name"),
        "spec": args.spec,
        "small": args.small,
        "cases": len(rows),
        "wall_seconds": wall,
        "case_wall_seconds": sum(r["wall_seconds"] or 0.0 for r in rows),
        "engine_version": health.get("engine_version"),
        "serve": cmd[1:],
        "cpu": model,
        "cores": os.cpu_count(),
        "avx512": avx512,
        "rows": rows,
    }

    def num(x, fmt):
        return "-" if x is None else format(x, fmt)

    print(f"{'case':>5} {'seed':>5} {'status':>8} {'threads':>7} {'wall s':>8} "
          f"{'steps':>8} {'M p-steps/s':>11} {'packing':>8} {'main cracks':>11}")
    for r in rows:
        reused = {True: "reused", False: "new", None: "-"}[r["packing_reused"]]
        speed = None if r["particle_steps_per_s"] is None else r["particle_steps_per_s"] / 1e6
        print(f"{r['id']:>5} {r['seed']:>5} {r['status']:>8} {num(r['threads'], 'd'):>7} "
              f"{num(r['wall_seconds'], '.1f'):>8} {num(r['steps'], 'd'):>8} "
              f"{num(speed, '.2f'):>11} {reused:>8} {num(r['main_cracks'], 'd'):>11}")
    print(f"{result['study']}: {len(rows)} cases in {wall:.1f} s from submission to finished "
          f"({result['case_wall_seconds']:.1f} s of case wall time; {result['engine_version']}; "
          f"{model}, {result['cores']} cores, AVX-512: {' '.join(avx512) or 'none'})")
    if not keep:
        print("(the data directory was temporary and is removed)")
    if args.json_out:
        Path(args.json_out).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json_out).write_text(json.dumps(result, indent=2) + "\n")
    return 0 if all(r["status"] == "done" for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
