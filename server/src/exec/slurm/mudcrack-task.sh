#!/bin/bash
# One task of a mudcrack job array: one case. `mudcrack serve --executor slurm` writes this
# script to <shared-dir>/mudcrack-task.sh and submits it as
#
#   sbatch --parsable --array=0-<N-1>%<throttle> --job-name=mudcrack-<array> \
#          --partition=<P> [--account=<A>] --time=<T> --cpus-per-task=<C> \
#          --no-requeue --export=NONE --chdir=<array dir> --output=slurm-%a.out \
#          <shared-dir>/mudcrack-task.sh <array dir> <mudcrack binary>
#
# (one argument vector: no shell ever sees a user's input; the scene is a file). Task i
# runs the scene <array dir>/i/scene.json and leaves in <array dir>/i/:
#   out/        the case's results: summary.json and the Parquet tables, written by
#               `mudcrack run` into out.tmp/ and renamed to out/ once complete
#   stderr      the run's error output (the service shows its tail when the task fails)
#   exit_code   the run's exit status, written last (under a temporary name, then renamed)
# The service never lets a task touch its SQLite database: it reads these files, moves out/
# into its data directory and records the case once.
#
# A site may pass its own script with --slurm-job-script (to load modules, say); it gets
# the same two arguments and must leave the same files.
set -u
array_dir="$1"
mudcrack="$2"
task="$array_dir/$SLURM_ARRAY_TASK_ID"
# The engine's threads: the CPUs Slurm gave the task (results do not depend on it).
threads="${SLURM_CPUS_PER_TASK:-1}"

# Settled packings live in <shared-dir>/packings, shared by every task: a case whose seed and
# sample were settled before (by any task) skips its deposition, with the same results.
packings="$(dirname "$(dirname "$array_dir")")/packings"

rm -rf "$task/out.tmp" "$task/exit_code.tmp"
"$mudcrack" run --scene "$task/scene.json" --out "$task/out.tmp" --threads "$threads" \
    --packings "$packings" >"$task/stdout" 2>"$task/stderr"
code=$?
if [ "$code" -eq 0 ]; then
    rm -rf "$task/out"
    mv "$task/out.tmp" "$task/out" || code=75
fi
echo "$code" >"$task/exit_code.tmp" && mv "$task/exit_code.tmp" "$task/exit_code"
exit "$code"
