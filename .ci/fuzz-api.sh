#!/usr/bin/env bash
# Fuzzes the HTTP API from its own OpenAPI document: schemathesis reads /api/openapi.json of a
# running `mudcrack serve` and checks that no answer is a 5xx and that every answer matches the
# document (status codes, content types, headers, schemas; bad input rejected, valid input
# accepted; the stateful phase follows the document's links).
#
# Usage: bash .ci/fuzz-api.sh MUDCRACK_BINARY [SCHEMATHESIS]
# SCHEMATHESIS defaults to target/ci-venv/bin/schemathesis. Builds nothing; exits non-zero on
# any failure. Takes about 40 s on 2 cores with a debug binary.
set -euo pipefail

bin=$(realpath "${1:?usage: fuzz-api.sh MUDCRACK_BINARY [SCHEMATHESIS]}")
here=$(cd "$(dirname "$0")" && pwd)
st=$(realpath "${2:-$here/../target/ci-venv/bin/schemathesis}")
python=$(dirname "$st")/python

scratch=$(mktemp -d)
server=""
cleanup() {
    if [ -n "$server" ]; then
        kill "$server" 2>/dev/null || true
        wait "$server" 2>/dev/null || true
    fi
    rm -rf "$scratch"
}
trap cleanup EXIT

# One worker and a 20-case limit: every sweep the fuzzer submits is a full-size scene (hours
# each); the hooks in fuzz_api.py cancel them at once, and until then at most one runs, on one
# core. Loopback, so no token: the document's security is optional (`{}`) for that reason.
"$bin" serve --data "$scratch/data" --bind 127.0.0.1:0 --workers 1 --max-cases 20 \
    >"$scratch/stdout" 2>"$scratch/server.log" &
server=$!
addr=""
for _ in $(seq 300); do
    addr=$(sed -n 's/^listening on //p' "$scratch/stdout" | head -n1)
    [ -n "$addr" ] && break
    kill -0 "$server" 2>/dev/null || { cat "$scratch/server.log" >&2; exit 1; }
    sleep 0.1
done
[ -n "$addr" ] || { echo "fuzz-api: the server did not start" >&2; exit 1; }
base="http://$addr"

# Done cases first, so the result routes answer real results.
"$python" "$here/fuzz_api.py" seed "$base"

# --exclude-path /api/events: it is a server-sent-event stream that never ends, so every call
# would only end at the request timeout (the e2e tests in tests/events.rs cover it).
# Fixed seed and max-examples: the same inputs each run, bounded in time; one client worker,
# so the order of calls (and so the state each sees) is the same too.
status=0
# From the scratch directory, so nothing it writes (.hypothesis/) lands in the tree.
(cd "$scratch" && PYTHONPATH="$here" SCHEMATHESIS_HOOKS=fuzz_api "$st" run \
    "$base/api/openapi.json" \
    --checks all \
    --exclude-path /api/events \
    --seed 17 \
    --max-examples 100 \
    --workers 1 \
    --request-timeout 30 \
    --generation-database none \
    --no-color) || status=$?

if grep -q "panicked" "$scratch/server.log"; then
    echo "fuzz-api: the server panicked:" >&2
    grep -A5 "panicked" "$scratch/server.log" >&2
    status=1
fi
if [ "$status" -ne 0 ]; then
    # A 5xx is logged there with its cause (the client sees only "see the server log").
    echo "fuzz-api: failed; the server's log ends:" >&2
    tail -n 40 "$scratch/server.log" >&2
fi
exit "$status"
