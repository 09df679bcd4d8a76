#!/usr/bin/env bash
# Runs one scene in both codes on the same packings, seed by seed:
#
#   peers/yade/compare.sh dry     DIR SEEDS [--set NAME=VALUE ...]
#   peers/yade/compare.sh tensile DIR SEEDS W_PCT [--set NAME=VALUE ...]
#
# SEEDS is a comma-separated list (1,2,3). For each seed, in DIR/seedK (DIR/w<W>/seedK for a
# tensile test), each step only if its result is missing, so a stopped comparison resumes:
#   1. mudcrack/   `mudcrack run` of the scene (one thread; packings kept in DIR/packings);
#   2. start.json  `mudcrack export` of that case: the same particles and bonds for YADE;
#   3. yade-run/   peers/yade/mudcrack_peer.py (dry or tensile) on start.json, in a private
#                  network namespace (YADE's launcher opens two ports);
#   4. yade/       (dry) `mudcrack import-peer`: YADE's run as a case directory.
# Then `mudcrack verify compare DIR` (dry) or `mudcrack verify tensile` (tensile) compares.
# MUDCRACK names the binary (default: target/release/mudcrack of this checkout). PEER_ARGS
# adds arguments to the peer script, e.g. PEER_ARGS="--max-wall 6000" to stop each YADE run
# in time; a dry run stopped that way is imported with --stopped-early, and `verify compare`
# reads that seed down to the water content it reached. A dry run stopped early (by
# --max-wall or --max-steps, or killed) goes on at the next compare.sh, from its last
# checkpoint (yade-run/checkpoint.json, every 20,000 steps; --resume), and the longer run is
# imported afresh: a full drying can be spread over several sittings.
set -euo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../.." && pwd)
mudcrack=${MUDCRACK:-$root/target/release/mudcrack}
mode=$1 dir=$2 seeds=$3
shift 3
w=""
if [ "$mode" = tensile ]; then
    w=$1
    shift
fi
sets=("$@")
ns=""
if unshare -n true 2>/dev/null; then ns="unshare -n"; fi
mkdir -p "$dir/packings"
for seed in ${seeds//,/ }; do
    if [ "$mode" = tensile ]; then
        case_dir="$dir/w$w/seed$seed"
        scene=(--set kind=tensile_test --set "drying.w_initial_pct=$w" "${sets[@]}" --set "seed=$seed")
    else
        case_dir="$dir/seed$seed"
        scene=("${sets[@]}" --set "seed=$seed")
    fi
    mkdir -p "$case_dir"
    if [ ! -f "$case_dir/mudcrack/summary.json" ]; then
        "$mudcrack" run "${scene[@]}" --threads 1 --packings "$dir/packings" \
            --out "$case_dir/mudcrack" > "$case_dir/mudcrack.log" 2>&1
    fi
    if [ ! -f "$case_dir/start.json" ]; then
        "$mudcrack" export "$case_dir/mudcrack" --threads 1 --packings "$dir/packings" \
            --out "$case_dir/start.json" > /dev/null
    fi
    resume=()
    if [ "$mode" = dry ]; then resume=(--resume); fi
    # A dry run to continue: none yet, one killed (its checkpoint is left) or one stopped by
    # --max-wall or --max-steps ("stopped": true; from its checkpoint, or from the start).
    if [ ! -f "$case_dir/yade-run/run.json" ] || [ -f "$case_dir/yade-run/checkpoint.json" ] ||
        grep -q '"stopped": true' "$case_dir/yade-run/run.json"; then
        # Its import, if any, is of the shorter run.
        rm -rf "$case_dir/yade" "$case_dir/yade-run/run.json"
        # PEER_ARGS unquoted: a list of words.
        $ns yade -j1 -n -x "$here/mudcrack_peer.py" "$mode" "$case_dir/start.json" \
            "$case_dir/yade-run" "${resume[@]}" ${PEER_ARGS:-} >> "$case_dir/yade-run.log" 2>&1
        # YADE's launcher exits 0 even when the script fails.
        if [ ! -f "$case_dir/yade-run/run.json" ]; then
            echo "seed $seed: YADE failed, see $case_dir/yade-run.log" >&2
            tail -3 "$case_dir/yade-run.log" >&2
            exit 1
        fi
    fi
    if [ "$mode" = dry ] && [ ! -f "$case_dir/yade/summary.json" ]; then
        stopped=()
        if grep -q '"complete": false' "$case_dir/yade-run/run.json"; then stopped=(--stopped-early); fi
        "$mudcrack" import-peer "$case_dir/start.json" "$case_dir/yade-run" --out "$case_dir/yade" \
            "${stopped[@]}"
    fi
    echo "seed $seed done: $case_dir"
done
