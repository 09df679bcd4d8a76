#!/usr/bin/env bash
# Stops the single-node cluster .ci/slurm-up.sh started in DIR (default /tmp/mudcrack-slurm):
# only the daemons of its pid files, never anything by name.
set -uo pipefail
dir="${1:-/tmp/mudcrack-slurm}"
for pidfile in "$dir/slurmd.pid" "$dir/slurmctld.pid" "$dir/munge/munged.pid"; do
    if [ -f "$pidfile" ] && kill -0 "$(cat "$pidfile")" 2>/dev/null; then
        kill "$(cat "$pidfile")"
    fi
done
