#!/usr/bin/env bash
# A one-node SLURM cluster on this machine, to try `benchmark.py --launcher slurm` without a cluster (CI uses it).
#
#   sudo bash benchmarks/slurm_local.sh up       install (apt-get: Debian 12, Ubuntu 22.04 or later) and start munge,
#                                                slurmctld and slurmd; once up, `up` again does nothing
#   sudo bash benchmarks/slurm_local.sh status   the partition and the queue
#   sudo bash benchmarks/slurm_local.sh down     cancel every job (all users') and stop the daemons
#
# It is for a machine without SLURM (a laptop, a container, CI): it refuses to touch a slurm.conf it did not write.
# The daemons are started by hand, not by systemd.
#
# The cluster: one node (this host's short name, all its cores and memory as `slurmd -C` reads them), one partition
# `debug` (the default, no time limit of its own), no accounting database (sacct answers "accounting storage is
# disabled": benchmark.py says so once and follows the jobs with squeue), process tracking without cgroups (works in
# a container), the time limit met to the minute (OverTimeLimit=0, KillWait=30 s) and a requeued job held 20 s, not
# the default 2 minutes, before it may start again (AuthInfo cred_expire: slurm.conf(5)). The daemons run as
# root, as CI does; their logs and state live under $SLURM_LOCAL_DIR (default /var/tmp/slurm-local).
set -euo pipefail

DIR=${SLURM_LOCAL_DIR:-/var/tmp/slurm-local}
CONF=/etc/slurm/slurm.conf
PARTITION=debug
MARK="# written by benchmarks/slurm_local.sh"

fail() { echo "slurm_local.sh: $*" >&2; exit 1; }

install_packages() {
    local tool missing=0
    for tool in slurmctld slurmd sbatch munged pgrep; do command -v $tool >/dev/null || missing=1; done
    [ $missing = 0 ] && return
    command -v apt-get >/dev/null || fail "slurmctld, slurmd, sbatch, munged or pgrep missing, and no apt-get"
    echo "installing slurmctld slurmd slurm-client munge procps (apt-get)"
    DEBIAN_FRONTEND=noninteractive apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends \
        slurmctld slurmd slurm-client munge procps >/dev/null
}

start_munge() {
    if [ ! -s /etc/munge/munge.key ]; then  # the package makes one; a minimal image may not
        dd if=/dev/urandom of=/etc/munge/munge.key bs=128 count=1 status=none
        chown munge:munge /etc/munge/munge.key && chmod 400 /etc/munge/munge.key
    fi
    mkdir -p /run/munge && chown munge:munge /run/munge
    if ! munge -n </dev/null >/dev/null 2>&1; then
        runuser -u munge -- munged
    fi
    for _ in $(seq 50); do munge -n </dev/null >/dev/null 2>&1 && return; sleep 0.1; done
    fail "munged did not start"
}

write_conf() {
    local host cpus mem
    host=$(hostname -s)
    # slurmd -C prints this node's line as slurmd sees it: CPUs, sockets, cores, threads, RealMemory
    read -r cpus mem < <(slurmd -C | awk '/^NodeName/ {
        for (i = 1; i <= NF; i++) { split($i, kv, "="); v[kv[1]] = kv[2] } print v["CPUs"], v["RealMemory"] }') || true
    [ -n "$cpus" ] && [ -n "$mem" ] || fail "could not read this node's CPUs and memory from slurmd -C"
    mkdir -p "$DIR/state" "$DIR/spool" "$DIR/log" /etc/slurm
    cat >"$CONF" <<EOF
$MARK: a one-node cluster on $host
ClusterName=spp-local
# loopback addresses: the host's name need not resolve (a container's may not)
SlurmctldHost=$host(127.0.0.1)
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
# a job's credential lifetime, which is also how long a requeued job waits before it may start again
AuthInfo=cred_expire=20
StateSaveLocation=$DIR/state
SlurmdSpoolDir=$DIR/spool
SlurmctldPidFile=$DIR/slurmctld.pid
SlurmdPidFile=$DIR/slurmd.pid
SlurmctldLogFile=$DIR/log/slurmctld.log
SlurmdLogFile=$DIR/log/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core_Memory
SchedulerType=sched/backfill
AccountingStorageType=accounting_storage/none
JobAcctGatherType=jobacct_gather/none
JobCompType=jobcomp/none
MpiDefault=none
ReturnToService=2
# the time limit is met to the minute: no grace beyond it, SIGKILL 30 s after SIGTERM
OverTimeLimit=0
KillWait=30
MinJobAge=60
NodeName=$host NodeAddr=127.0.0.1 CPUs=$cpus RealMemory=$mem State=UNKNOWN
PartitionName=$PARTITION Nodes=$host Default=YES MaxTime=INFINITE State=UP
EOF
}

wait_idle() {
    for _ in $(seq 100); do
        state=$(sinfo -h -p "$PARTITION" -o %T 2>/dev/null || true)
        case "$state" in idle*|mixed*|allocated*) return ;; esac
        sleep 0.3
    done
    tail -5 "$DIR/log/slurmctld.log" "$DIR/log/slurmd.log" >&2 || true
    fail "the node did not come up (state: ${state:-none}); logs in $DIR/log"
}

ours() {  # no slurm.conf yet, or the one this script wrote
    [ ! -e "$CONF" ] || head -1 "$CONF" | grep -q "^$MARK"
}

up() {
    [ "$(id -u)" = 0 ] || fail "run as root (the daemons need it): sudo bash $0 up"
    ours || fail "$CONF exists and was not written by this script: this machine has SLURM already; use it"
    if [ -e "$CONF" ] && pgrep -x slurmctld >/dev/null && pgrep -x slurmd >/dev/null \
        && sinfo -h -p "$PARTITION" -o %a 2>/dev/null | grep -q up; then
        echo "SLURM already up: partition $PARTITION on $(hostname -s)"  # its jobs go on
        return
    fi
    install_packages
    start_munge
    write_conf
    down_daemons
    # -c: a clean start, no jobs or state left from an earlier cluster in $DIR
    slurmctld -c
    slurmd
    wait_idle
    echo "SLURM $(sinfo --version | awk '{print $2}') up: partition $PARTITION on $(hostname -s)," \
        "$(sinfo -h -o '%c CPUs, %m MB'); logs in $DIR/log; stop with: bash $0 down"
}

down_daemons() {
    pkill -x slurmd 2>/dev/null || true
    pkill -x slurmctld 2>/dev/null || true
    for _ in $(seq 50); do
        pgrep -x slurmd >/dev/null || pgrep -x slurmctld >/dev/null || return 0
        sleep 0.1
    done
    pkill -9 -x slurmd 2>/dev/null || true
    pkill -9 -x slurmctld 2>/dev/null || true
}

down() {
    ours || fail "$CONF was not written by this script: not stopping this machine's SLURM"
    if command -v scancel >/dev/null && sinfo -h >/dev/null 2>&1; then
        squeue -h -o %A 2>/dev/null | sort -u | xargs -r scancel --full --quiet 2>/dev/null || true
        for _ in $(seq 100); do [ -z "$(squeue -h 2>/dev/null)" ] && break; sleep 0.3; done
    fi
    down_daemons
    pkill -x munged 2>/dev/null || true
    echo "SLURM down"
}

case "${1:-}" in
    up) up ;;
    down) down ;;
    status) sinfo && squeue ;;
    *) fail "usage: bash $0 up|status|down" ;;
esac
