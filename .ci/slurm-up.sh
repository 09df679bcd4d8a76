#!/usr/bin/env bash
# Starts a single-node Slurm cluster on loopback for the Slurm executor's tests
# (tests/slurm.rs) and prints `export SLURM_CONF=...` for the caller to eval.
#
#   eval "$(bash .ci/slurm-up.sh [DIR])"     # DIR default: /tmp/mudcrack-slurm
#   bash .ci/slurm-down.sh [DIR]             # stops the daemons started here, by pid
#
# Everything of the cluster lives in DIR: a private munge key and socket (a system munged,
# if any, is not used), slurm.conf, state, spool, logs and pid files. The daemons listen on
# their own ports (16817/16818), so they never meet a Slurm of the host. Debian's slurm-wlm
# 22.05 with proctrack/linuxproc and task/none (no cgroups, which containers often lack),
# select/cons_tres, no accounting (so no sacct: finished jobs stay visible in `scontrol` for
# MinJobAge), the node named by the short host name at 127.0.0.1. The daemons run at nice 19,
# and so do the tasks they start: the machine is shared.
# Idempotent: a cluster already answering in DIR is reused.
set -euo pipefail
dir="${1:-/tmp/mudcrack-slurm}"
mkdir -p "$dir"
dir="$(cd "$dir" && pwd)"
conf="$dir/slurm.conf"

if ! command -v slurmctld >/dev/null 2>&1 || ! command -v munged >/dev/null 2>&1 \
    || ! command -v sbatch >/dev/null 2>&1; then
    apt-get update -qq >&2
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq slurmctld slurmd slurm-client munge >&2
fi

alive() { [ -f "$1" ] && kill -0 "$(cat "$1")" 2>/dev/null; }

if alive "$dir/slurmctld.pid" && alive "$dir/slurmd.pid" \
    && SLURM_CONF="$conf" sinfo -h -o %T 2>/dev/null | grep -qE '^(idle|mixed|allocated)'; then
    echo "slurm-up: reusing the cluster in $dir" >&2
    echo "export SLURM_CONF=$conf"
    exit 0
fi

mkdir -p "$dir/munge" "$dir/state" "$dir/spool" "$dir/log"
chmod 700 "$dir/munge"
# munge: a key of our own, a socket of our own.
if [ ! -f "$dir/munge/munge.key" ]; then
    mungekey --create --keyfile="$dir/munge/munge.key" >&2
fi
chmod 600 "$dir/munge/munge.key"
socket="$dir/munge/munge.socket"
if ! alive "$dir/munge/munged.pid"; then
    # --force: munged refuses a socket directory it does not own as the munge user; here
    # everything runs as root in a private directory.
    nice -n 19 munged --force --key-file="$dir/munge/munge.key" --socket="$socket" \
        --pid-file="$dir/munge/munged.pid" --log-file="$dir/munge/munged.log" \
        --seed-file="$dir/munge/munge.seed"
fi

host="$(hostname -s)"
# Cores as slurmd sees them, so the node's line matches the machine and it is not drained.
node_hw="$(slurmd -C | head -n1 | sed -e 's/^NodeName=[^ ]* //' -e 's/ *RealMemory=[0-9]*//')"
cat >"$conf" <<EOF
# Written by .ci/slurm-up.sh: a single-node cluster for mudcrack's tests.
ClusterName=mudcrack-ci
SlurmctldHost=$host(127.0.0.1)
SlurmctldPort=16817
SlurmdPort=16818
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$socket
StateSaveLocation=$dir/state
SlurmdSpoolDir=$dir/spool
SlurmctldPidFile=$dir/slurmctld.pid
SlurmdPidFile=$dir/slurmd.pid
SlurmctldLogFile=$dir/log/slurmctld.log
SlurmdLogFile=$dir/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
AccountingStorageType=accounting_storage/none
JobAcctGatherType=jobacct_gather/none
JobCompType=jobcomp/none
MpiDefault=none
SwitchType=switch/none
ReturnToService=2
# Finished jobs stay in scontrol this long (there is no accounting to ask later).
MinJobAge=300
SchedulerType=sched/backfill
SchedulerParameters=sched_interval=2
MaxArraySize=10001
InactiveLimit=0
KillWait=5
Waittime=0
NodeName=$host NodeAddr=127.0.0.1 $node_hw State=UNKNOWN
PartitionName=debug Nodes=$host Default=YES MaxTime=INFINITE State=UP
EOF

export SLURM_CONF="$conf"
alive "$dir/slurmctld.pid" || nice -n 19 slurmctld -f "$conf"
alive "$dir/slurmd.pid" || nice -n 19 slurmd -f "$conf"

# Ready when the node is idle (a fresh node starts "unknown", then registers).
for _ in $(seq 1 60); do
    if sinfo -h -o %T 2>/dev/null | grep -qE '^(idle|mixed|allocated)$'; then
        echo "slurm-up: node $host ready ($(sinfo -h -o '%P %T %c CPUs'))" >&2
        echo "export SLURM_CONF=$conf"
        exit 0
    fi
    sleep 1
done
echo "slurm-up: the node did not become idle; logs in $dir/log" >&2
sinfo -N -l >&2 || true
tail -n 30 "$dir/log/slurmctld.log" "$dir/log/slurmd.log" >&2 || true
exit 1
