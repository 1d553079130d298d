#!/usr/bin/env bash
# `reproduce-tables --launcher slurm` against a real single-node Slurm cluster.
#
# Starts munged, slurmctld and slurmd (Debian's slurm-wlm packages, installed here with apt when
# absent, which needs root) on this machine with a throw-away configuration, submits the smoke
# profile of two experiments as Slurm job arrays with `--wait`, checks that every run completed
# through Slurm and that the tables were collected, and stops the daemons again.
#
# Usage: tests/slurm/run.sh SSD_BINARY   (`cargo xtask test` runs it when it is root)
set -euo pipefail

ssd=$(realpath "$1")
root=$(cd "$(dirname "$0")/../.." && pwd)
work=$(mktemp -d /tmp/ssd-slurm.XXXXXX)
log() { echo "slurm test: $*" >&2; }

if ! command -v slurmctld >/dev/null || ! command -v slurmd >/dev/null || ! command -v munged >/dev/null; then
    if [ "$(id -u)" != 0 ]; then
        log "needs slurmctld, slurmd and munged (Debian: apt-get install slurmctld slurmd slurm-client munge) or root to install them"
        exit 1
    fi
    log "installing slurmctld slurmd slurm-client munge with apt"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq >/dev/null
    apt-get install -y -qq --no-install-recommends slurmctld slurmd slurm-client munge >/dev/null
fi

host=$(hostname -s)
cpus=$(nproc)
mem_mb=$(( $(awk '/MemTotal/ {print $2}' /proc/meminfo) / 1024 - 512 ))
mkdir -p "$work/state" "$work/spool" "$work/munge" "$work/run"
conf="$work/slurm.conf"
cat > "$conf" <<EOF
ClusterName=ssd-test
SlurmctldHost=$host
SlurmctldPort=16817
SlurmdPort=16818
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
AuthInfo=socket=$work/munge/munge.socket
StateSaveLocation=$work/state
SlurmdSpoolDir=$work/spool
SlurmctldPidFile=$work/run/slurmctld.pid
SlurmdPidFile=$work/run/slurmd.pid
SlurmctldLogFile=$work/slurmctld.log
SlurmdLogFile=$work/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
ReturnToService=2
MpiDefault=none
NodeName=$host CPUs=$cpus RealMemory=$mem_mb State=UNKNOWN
PartitionName=test Nodes=$host Default=YES MaxTime=INFINITE State=UP
EOF
export SLURM_CONF="$conf"

cleanup() {
    for daemon in slurmd slurmctld munged; do
        [ -f "$work/run/$daemon.pid" ] && kill "$(cat "$work/run/$daemon.pid")" 2>/dev/null || true
    done
    # Whatever is left of this cluster (e.g. slurmctld's slurmscriptd).
    pkill -f "$work" 2>/dev/null || true
    sleep 1
    [ -n "${keep:-}" ] || rm -rf "$work"
}
# The work folder (logs, configs) stays for inspection unless the test passes.
keep=1
trap cleanup EXIT

log "starting munged, slurmctld and slurmd in $work"
munged --force --socket="$work/munge/munge.socket" --pid-file="$work/run/munged.pid" \
    --log-file="$work/munged.log" --seed-file="$work/munge/seed"
slurmctld -f "$conf"
slurmd -f "$conf"
for _ in $(seq 60); do
    state=$(sinfo --noheader --format=%T 2>/dev/null || true)
    [ "$state" = idle ] && break
    sleep 1
done
if [ "$state" != idle ]; then
    log "the node did not become idle (state: ${state:-none}); slurmctld.log and slurmd.log:"
    tail -20 "$work/slurmctld.log" "$work/slurmd.log" >&2 || true
    exit 1
fi
log "cluster up: $(sinfo --noheader --format='%P %D %c %T')"

cd "$work"
"$ssd" reproduce-tables --profile smoke --envs maze2d-umaze,fetch-push --seeds 2 \
    --configs "$root/configs" --launcher slurm --wait 2>&1 | tee "$work/reproduce.out"

fail() { log "FAIL: $*"; tail -30 "$work"/results/smoke/slurm/logs/* >&2 || true; exit 1; }
grep -q "submitted .*maze2d-umaze.sbatch (2 runs) as job" "$work/reproduce.out" || fail "no maze2d-umaze array"
grep -q "submitted .*fetch-push.sbatch (2 runs) as job" "$work/reproduce.out" || fail "no fetch-push array"
for run in maze2d-umaze/smoke-seed0 maze2d-umaze/smoke-seed1 fetch-push/smoke-seed0 fetch-push/smoke-seed1; do
    [ -f "runs/$run/reproduce.json" ] || fail "runs/$run did not complete"
done
logs=$(ls results/smoke/slurm/logs | wc -l)
[ "$logs" -eq 4 ] || fail "expected 4 array task logs, found $logs"
grep -q "FetchPush" results/smoke/tables.md || fail "the tables were not collected"
log "PASS: 2 job arrays, 4 array tasks, tables collected"
keep=
