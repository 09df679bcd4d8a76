"""Helpers of .ci/fuzz-api.sh, in two roles.

As a script, `python fuzz_api.py seed URL` submits one tiny sweep (a desiccation case and a
tensile test, each well under a second of engine time) and waits until both are done, so the
fuzzer finds real results behind the result routes (JSON tables, a snapshot, a PNG, the
Parquet table) through the document's links, instead of only 404s.

As schemathesis's hooks module (SCHEMATHESIS_HOOKS=fuzz_api), it
- cancels every sweep the fuzzer creates right after the 201: those are full-size scenes (hours
  of engine time each) that would otherwise take the worker's core for the rest of the run.
  Cancelling is itself a documented call; the sweep stays stored, so the links from the 201
  still lead somewhere;
- lets a schema-valid sweep be refused where the refusal is right and the document cannot say
  so: the scene overrides of `base` and `vary` are checked against the engine's scene (names,
  types, ranges, zip lengths, a name in both), and the case limit is the server's
  `--max-cases`. Only those refusals, told by the error body's `field`, are let through.
"""

import json
import sys
import time
import urllib.request

import schemathesis

# The e2e tests' tiny scenes (server/tests/common/mod.rs, server/tests/reanalyse.rs).
SEED = {
    "name": "fuzz seed",
    "base": {
        "sample.length_mm": 6,
        "sample.height_mm": 3,
        "drying.w_final_pct": 25,
        "tensile.length_mm": 6,
        "tensile.width_mm": 3,
        "tensile.grip_mm": 1,
    },
    "vary": {"kind": ["desiccation", "tensile_test"]},
}


def call(method, url, body=None):
    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(url, data=data, method=method)
    if data is not None:
        req.add_header("Content-Type", "application/json")
    with urllib.request.urlopen(req, timeout=30) as r:
        return json.loads(r.read())


def seed(base, timeout_secs=300):
    sweep = call("POST", f"{base}/api/sweeps", SEED)
    deadline = time.monotonic() + timeout_secs
    while True:
        s = call("GET", f"{base}/api/sweeps/{sweep['id']}")
        if s["finished"]:
            break
        if time.monotonic() > deadline:
            sys.exit(f"seed sweep not finished after {timeout_secs} s: {s}")
        time.sleep(0.5)
    if s["counts"]["done"] != s["case_count"]:
        sys.exit(f"seed sweep did not run to done: {s}")
    print(f"seeded sweep {sweep['id']}: {s['case_count']} done cases")


def is_scene_refusal(response):
    """A 422 naming a field of `base` or `vary`, or the 413 of the case limit."""
    if response.status_code not in (413, 422):
        return False
    try:
        field = response.json()["field"]
    except (ValueError, KeyError, TypeError):
        return False
    if response.status_code == 413:
        return field == "vary"
    return any(field == p or field.startswith(p + ".") for p in ("base", "vary"))


@schemathesis.hook
def filter_failure(ctx, failure, case, response):
    create = case.operation.method.upper() == "POST" and case.operation.path == "/api/sweeps"
    accepted = failure.code == "ST202" and create and is_scene_refusal(response)
    return not accepted


@schemathesis.hook
def after_call(ctx, case, response):
    op = case.operation
    if op.method.upper() == "POST" and op.path == "/api/sweeps" and response.status_code == 201:
        base = response.request.url.rsplit("/api/sweeps", 1)[0]
        call("POST", f"{base}/api/sweeps/{response.json()['id']}/cancel")


if __name__ == "__main__":
    if len(sys.argv) != 3 or sys.argv[1] != "seed":
        sys.exit("usage: fuzz_api.py seed BASE_URL")
    seed(sys.argv[2])
