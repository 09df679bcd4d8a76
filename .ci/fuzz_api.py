"""Helpers of .ci/fuzz-api.sh, in two roles.

As a script, `python fuzz_api.py seed URL` submits two tiny sweeps (a desiccation case and a
tensile test, each well under a second of engine time; a Morris study of two cases) and a tiny
calibration, and waits until they are done, so the fuzzer finds real results behind the result
routes (JSON tables, a snapshot, a PNG, the Parquet table, a calibration and its plot) through
the document's links, instead of only 404s.

As schemathesis's hooks module (SCHEMATHESIS_HOOKS=fuzz_api), it
- cancels every sweep and calibration the fuzzer creates right after the 201: those are
  full-size scenes (hours of engine time each, minutes for a calibration) that would otherwise
  take the worker's core for the rest of the run.
  Cancelling is itself a documented call; the sweep stays stored, so the links from the 201
  still lead somewhere;
- lets a schema-valid sweep be refused where the refusal is right and the document cannot say
  so: the scene overrides of `base` and `vary` are checked against the engine's scene (names,
  types, ranges, zip lengths, a name in both), the case limit is the server's `--max-cases`,
  and the metrics a sensitivity can be read for are those the sweep's done cases have. Only
  those refusals, told by the error body's `field`, are let through.
"""

import json
import sys
import time
import urllib.error
import urllib.request

import schemathesis

# The e2e tests' tiny scenes (tests/common/mod.rs, tests/reanalyse.rs).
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
# A Morris study of one factor (2 cases), so the sensitivity routes answer 200 too.
SEED_MORRIS = {
    "name": "fuzz seed: morris",
    "base": {"sample.length_mm": 6, "sample.height_mm": 3, "drying.w_final_pct": 25},
    "mode": "morris",
    "vary": {"base.bond_factor": {"from": 0.5, "to": 2}},
    "trajectories": 1,
}


# Eqs. 13-14 at three water contents on a 6 x 3 mm specimen, one seed: a few seconds.
SEED_CALIBRATION = {
    "name": "fuzz seed: calibration",
    "base": {"tensile.length_mm": 6, "tensile.width_mm": 3, "tensile.grip_mm": 1},
    "targets": {
        "sigma_t_kpa": {"offset": 0, "scale": 680.143, "rate": 0.124},
        "e_mpa": {"offset": 0.736, "scale": 229.3, "rate": 0.27},
        "w_pct": [16.4, 21.3, 26.2],
    },
    "seeds": [1],
}


def call(method, url, body=None):
    data = None if body is None else json.dumps(body).encode()
    req = urllib.request.Request(url, data=data, method=method)
    if data is not None:
        req.add_header("Content-Type", "application/json")
    with urllib.request.urlopen(req, timeout=30) as r:
        return json.loads(r.read())


def seed(base, timeout_secs=300):
    for spec in (SEED, SEED_MORRIS):
        seed_one(base, spec, timeout_secs)
    seed_calibration(base, timeout_secs)


def seed_calibration(base, timeout_secs):
    c = call("POST", f"{base}/api/calibrations", SEED_CALIBRATION)
    deadline = time.monotonic() + timeout_secs
    while True:
        c = call("GET", f"{base}/api/calibrations/{c['id']}")
        if c["status"] not in ("queued", "running"):
            break
        if time.monotonic() > deadline:
            sys.exit(f"seed calibration not finished after {timeout_secs} s: {c['status']}")
        time.sleep(0.5)
    if c["status"] != "done":
        sys.exit(f"seed calibration did not run to done: {c['status']}: {c['last_error']}")
    print(f"seeded calibration {c['id']}: {c['rounds']} rounds")


def seed_one(base, spec, timeout_secs):
    sweep = call("POST", f"{base}/api/sweeps", spec)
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


def is_calibration_refusal(response):
    """A 422 naming a field of `base` (the scene's rules) or of `targets` (positive over the
    water contents, at distinct ones): the document gives their shape, not these rules."""
    if response.status_code != 422:
        return False
    try:
        field = response.json()["field"]
    except (ValueError, KeyError, TypeError):
        return False
    return any(field == p or field.startswith((p + ".", p + "[")) for p in ("base", "targets"))


def is_metric_refusal(response):
    """A 422 naming `metric`: which metrics a sweep has depends on its cases (a tensile
    test's are not a drying's), so the document cannot enumerate them."""
    if response.status_code != 422:
        return False
    try:
        return response.json()["field"] == "metric"
    except (ValueError, KeyError, TypeError):
        return False


@schemathesis.hook
def filter_failure(ctx, failure, case, response):
    op = case.operation
    create = op.method.upper() == "POST" and op.path == "/api/sweeps"
    sensitivity = op.method.upper() == "GET" and op.path.startswith("/api/sweeps/{id}/sensitivity")
    calibrate = op.method.upper() == "POST" and op.path == "/api/calibrations"
    accepted = failure.code == "ST202" and (
        (create and is_scene_refusal(response))
        or (sensitivity and is_metric_refusal(response))
        or (calibrate and is_calibration_refusal(response))
    )
    return not accepted


@schemathesis.hook
def after_call(ctx, case, response):
    op = case.operation
    if op.method.upper() == "POST" and op.path == "/api/sweeps" and response.status_code == 201:
        base = response.request.url.rsplit("/api/sweeps", 1)[0]
        call("POST", f"{base}/api/sweeps/{response.json()['id']}/cancel")
    if op.method.upper() == "POST" and op.path == "/api/calibrations" and response.status_code == 201:
        base = response.request.url.rsplit("/api/calibrations", 1)[0]
        try:
            call("POST", f"{base}/api/calibrations/{response.json()['id']}/cancel")
        except urllib.error.HTTPError as e:
            if e.code != 409:  # 409: it had already ended, nothing to cancel
                raise


if __name__ == "__main__":
    if len(sys.argv) != 3 or sys.argv[1] != "seed":
        sys.exit("usage: fuzz_api.py seed BASE_URL")
    seed(sys.argv[2])
