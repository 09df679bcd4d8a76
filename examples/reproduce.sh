#!/usr/bin/env bash
# Runs the paper's studies (examples/studies/*.json) on a running `mudcrack serve`, waits for
# them, and collects each study's results into OUT/<study>/ for `mudcrack report`.
#
#   examples/reproduce.sh [--small] [--resume] [--no-wait] [--out DIR] [--only a,b,...] [URL]
#
#   URL        the service (default $MUDCRACK_URL, else http://127.0.0.1:8080, serve's default)
#   --small    shrink every scene and use fewer seeds, to test the chain in minutes; the
#              numbers then say nothing about the paper (also MUDCRACK_SMALL=1)
#   --resume   reuse the sweep ids in OUT/<study>/sweep_id instead of submitting again (after
#              an interrupted wait; resubmitting is cheap too: the service reuses the result
#              of every case it has already computed)
#   --no-wait  collect what is done now instead of waiting for every case (with --resume:
#              a look at studies still running; the report counts the cases not done)
#   --out DIR  where to collect (default $MUDCRACK_OUT, else out/reproduction)
#   --only L   only these studies (comma-separated file names without .json); the
#              sensitivity studies (morris-five-factors) run only when named here
#
# Environment: MUDCRACK_TOKEN (sent as a bearer token on POST, needed off loopback);
# MUDCRACK_POLL_SECS (default 10, 1 in small mode); MUDCRACK_TIMEOUT_SECS (give up waiting
# after this long; default 0 = wait for ever); MUDCRACK_SMALL_BASE (the scene overrides of
# small mode, as JSON object members) and MUDCRACK_SMALL_REPLICATES (default 2).
#
# Needs only bash, curl, sed, grep and tr: the service's JSON is compact, so the few fields
# read here (ids, status, snapshot water contents) are picked out with patterns.
#
# Collected per study: study.json (the spec as submitted), sweep_id, sweep.json (counts),
# cases.json (one row per case), results.parquet (the cases table), and per case
# cases/<id>/case.json, cracks.json (desiccation cases) and final_cracks.png; for the
# studies in SEQUENCE_STUDIES the first seed of every point also gets the crack and force
# pictures of every snapshot (cracks_w<w>.png, forces_w<w>.png), for the figures of the
# crack sequence (Figs. 8, 10). OUT/run.txt records the command, date, machine and mode.
set -euo pipefail

here=$(cd "$(dirname "$0")" && pwd)
studies_dir="$here/studies"
url=${MUDCRACK_URL:-http://127.0.0.1:8080}
out=${MUDCRACK_OUT:-out/reproduction}
small=${MUDCRACK_SMALL:-0}
resume=0
nowait=0
only=""
SEQUENCE_STUDIES="baseline side-walls"

while [ $# -gt 0 ]; do
    case "$1" in
        --small) small=1 ;;
        --resume) resume=1 ;;
        --no-wait) nowait=1 ;;
        --out) out=$2; shift ;;
        --out=*) out=${1#--out=} ;;
        --only) only=$2; shift ;;
        --only=*) only=${1#--only=} ;;
        -h|--help) sed -n '2,32p' "$0"; exit 0 ;;
        -*) echo "unknown option $1 (see --help)" >&2; exit 2 ;;
        *) url=$1 ;;
    esac
    shift
done
url=${url%/}

# Small mode: a short bar (about 100 particles) that still cracks, dried over the paper's
# whole range with a 10x faster schedule, and a small tensile specimen. The overrides go
# first in each study's "base", so a study's own settings (the alpha study's final w) win.
small_base=${MUDCRACK_SMALL_BASE:-'"sample.length_mm": 10, "sample.height_mm": 3, "numerics.drying_speedup": 10, "tensile.length_mm": 8, "tensile.width_mm": 3, "tensile.grip_mm": 1.5'}
small_replicates=${MUDCRACK_SMALL_REPLICATES:-2}
poll=${MUDCRACK_POLL_SECS:-$([ "$small" = 1 ] && echo 1 || echo 10)}
timeout=${MUDCRACK_TIMEOUT_SECS:-0}

auth=()
if [ -n "${MUDCRACK_TOKEN:-}" ]; then
    auth=(-H "Authorization: Bearer $MUDCRACK_TOKEN")
fi

say() { printf '%s\n' "$*" >&2; }
die() { say "error: $*"; exit 1; }

# GET a path of the service into a file (fails on HTTP errors).
get() { curl -fsS --retry 3 --retry-connrefused -o "$2" "$url$1"; }

# The first integer value of a key in a compact JSON document on stdin.
json_int() { grep -o "\"$1\": *-\{0,1\}[0-9]*" | head -n 1 | sed 's/.*: *//'; }

mkdir -p "$out"
curl -fsS -o "$out/health.json" "$url/api/health" \
    || die "no mudcrack service at $url (start it with: mudcrack serve)"

# The studies to run, in file order.
studies=()
for f in "$studies_dir"/*.json; do
    name=$(basename "$f" .json)
    # A scene file beside the studies (laws-pattern.json: bond laws for --scene or a
    # sweep's base) is not a sweep: it has no name.
    grep -q '"name" *:' "$f" || continue
    if [ -n "$only" ] && ! printf ',%s,' "$only" | grep -q ",$name,"; then
        continue
    fi
    # A sensitivity study (morris, sobol) is not one of the paper's figures and costs far
    # more cases: it runs only when --only names it (and `mudcrack report` skips it).
    if [ -z "$only" ] && grep -Eq '"mode": *"(morris|sobol)"' "$f"; then
        continue
    fi
    studies+=("$name")
done
[ ${#studies[@]} -gt 0 ] || die "no study matches --only $only"

{
    echo "command: $0 $( [ "$small" = 1 ] && echo --small ) --out $out $url"
    echo "date: $(date -u +%Y-%m-%dT%H:%M:%SZ)"
    echo "machine: $(uname -srm) on $(hostname)"
    echo "mode: $( [ "$small" = 1 ] && echo small || echo full )"
    [ "$small" = 1 ] && echo "small_base: {$small_base}" && echo "small_replicates: $small_replicates"
    echo "service: $url"
    echo "health: $(cat "$out/health.json")"
} > "$out/run.txt"
if [ "$small" = 1 ]; then echo small > "$out/mode"; else echo full > "$out/mode"; fi

# The spec of a study as submitted: in small mode with the overrides injected.
spec_of() {
    local f=$1
    if [ "$small" = 1 ]; then
        grep -q '"base": *{ *"' "$f" || die "$f: small mode needs a non-empty \"base\" object"
        sed -e "s/\"base\": *{/\"base\": {$small_base, /" \
            -e "s/\"replicates\": *[0-9]*/\"replicates\": $small_replicates/" \
            -e 's/"name": *"/"name": "[small] /' "$f"
    else
        cat "$f"
    fi
}

# Submit every study first, so the service's workers can run them all.
for s in "${studies[@]}"; do
    d="$out/$s"
    mkdir -p "$d"
    if [ "$resume" = 1 ] && [ -s "$d/sweep_id" ]; then
        say "$s: resuming sweep $(cat "$d/sweep_id")"
        continue
    fi
    rm -rf "$d/cases"
    spec_of "$studies_dir/$s.json" > "$d/study.json"
    resp=$(curl -sS "${auth[@]}" -w '\n%{http_code}' -X POST -H 'content-type: application/json' \
        --data-binary @"$d/study.json" "$url/api/sweeps") || die "$s: cannot reach $url"
    code=${resp##*$'\n'}
    body=${resp%$'\n'*}
    [ "$code" = 201 ] || die "$s: the service refused the sweep ($code): $body"
    id=$(printf '%s' "$body" | json_int id)
    [ -n "$id" ] || die "$s: no sweep id in $body"
    echo "$id" > "$d/sweep_id"
    say "$s: sweep $id, $(printf '%s' "$body" | json_int case_count) cases"
done

# Wait until no case of any study is queued or running.
t0=$(date +%s)
while :; do
    pending=0
    line=""
    for s in "${studies[@]}"; do
        id=$(cat "$out/$s/sweep_id")
        get "/api/sweeps/$id" "$out/$s/sweep.json" || die "$s: cannot read sweep $id"
        done_n=$(json_int done < "$out/$s/sweep.json")
        total=$(json_int case_count < "$out/$s/sweep.json")
        line="$line $s $done_n/$total"
        grep -q '"finished": *true' "$out/$s/sweep.json" || pending=$((pending + 1))
    done
    say "[$(( $(date +%s) - t0 )) s]$line"
    [ "$pending" = 0 ] && break
    [ "$nowait" = 1 ] && say "not waiting: $pending studies still running" && break
    if [ "$timeout" != 0 ] && [ $(( $(date +%s) - t0 )) -ge "$timeout" ]; then
        die "gave up after $timeout s; re-run with --resume to keep waiting"
    fi
    sleep "$poll"
done

# Collect.
for s in "${studies[@]}"; do
    d="$out/$s"
    id=$(cat "$d/sweep_id")
    get "/api/sweeps/$id/cases" "$d/cases.json"
    get "/api/sweeps/$id/results.parquet" "$d/results.parquet"
    ids=$(grep -o '"id": *[0-9]*' "$d/cases.json" | sed 's/.*: *//')
    failed=0
    for c in $ids; do
        cd_="$d/cases/$c"
        mkdir -p "$cd_"
        get "/api/cases/$c" "$cd_/case.json"
        if ! grep -q '"status": *"done"' "$cd_/case.json"; then
            failed=$((failed + 1))
            continue
        fi
        grep -q '"kind": *"tensile_test"' "$cd_/case.json" && continue
        get "/api/cases/$c/cracks" "$cd_/cracks.json"
        get "/api/cases/$c/image.png?kind=cracks" "$cd_/final_cracks.png"
        case " $SEQUENCE_STUDIES " in *" $s "*) ;; *) continue ;; esac
        [ "$(json_int replicate < "$cd_/case.json")" = 0 ] || continue
        ws=$(sed -n 's/.*"snapshot_w_pct": *\[\([^]]*\)\].*/\1/p' "$cd_/case.json" | tr ',' ' ')
        for w in $ws; do
            wf=$(printf '%.2f' "$w")
            get "/api/cases/$c/image.png?kind=cracks&w=$w" "$cd_/cracks_w$wf.png"
            get "/api/cases/$c/image.png?kind=forces&w=$w" "$cd_/forces_w$wf.png"
        done
    done
    n=$(printf '%s\n' $ids | grep -c . || true)
    say "$s: collected $n cases into $d$( [ "$failed" -gt 0 ] && echo " ($failed not done)")"
done
say "done; now: mudcrack report --input $out"
