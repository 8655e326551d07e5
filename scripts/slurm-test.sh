#!/usr/bin/env bash
# A real Slurm job array on this machine: installs Debian's slurm-wlm and munge if they are
# missing, starts munged, slurmctld and slurmd as a one-node cluster (its own config, state,
# ports and munge socket in a temporary folder), submits a reduced paper_fig9.ron
# (tests/fixtures/slurm_fig9.ron) as an `sbatch --array` of N shards, waits, runs
# `engine merge`, and requires the merged results.json to equal a single-process run byte for
# byte. It stops the daemons it started; a failure says which step broke.
#
#   scripts/slurm-test.sh            (after `cargo build --release`; run from anywhere)
#   DEADSTICK_ENGINE=path/to/engine SLURM_SHARDS=4 scripts/slurm-test.sh
set -euo pipefail
cd "$(dirname "$0")/.."
ROOT="$(pwd -P)"
SHARDS="${SLURM_SHARDS:-4}"
SCENARIO="tests/fixtures/slurm_fig9.ron"
ENGINE="${DEADSTICK_ENGINE:-${CARGO_TARGET_DIR:-$ROOT/target}/release/engine}"
STEP="start"
fail() { echo "slurm-test: FAILED at step '$STEP': $*" >&2; exit 1; }
trap 'echo "slurm-test: FAILED at step '"'"'$STEP'"'"' (exit $?)" >&2' ERR
step() { STEP="$1"; echo "slurm-test: $1"; }

step "find the engine"
[ -x "$ENGINE" ] || fail "no engine at $ENGINE (run cargo build --release, or set DEADSTICK_ENGINE)"
ENGINE="$(cd "$(dirname "$ENGINE")" && pwd -P)/$(basename "$ENGINE")"

step "install slurm-wlm and munge"
if ! command -v slurmctld >/dev/null || ! command -v slurmd >/dev/null \
    || ! command -v sbatch >/dev/null || ! command -v munged >/dev/null; then
    command -v apt-get >/dev/null || fail "Slurm is not installed and there is no apt-get"
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq >/dev/null
    apt-get install -y -qq slurmctld slurmd slurm-client munge >/dev/null \
        || fail "apt-get install slurmctld slurmd slurm-client munge"
fi

WORK="$(mktemp -d "${TMPDIR:-/tmp}/deadstick-slurm.XXXXXX")"
PIDS=()
cleanup() {
    for p in "${PIDS[@]}"; do kill "$p" 2>/dev/null || true; done
    for p in "${PIDS[@]}"; do wait "$p" 2>/dev/null || true; done
    rm -rf "$WORK"
}
trap cleanup EXIT

step "start munged"
mkdir -p "$WORK/munge"
dd if=/dev/urandom of="$WORK/munge/munge.key" bs=1024 count=1 status=none
chmod 400 "$WORK/munge/munge.key"
chmod 700 "$WORK/munge"
SOCKET="$WORK/munge/munge.socket"
munged --force --foreground --socket="$SOCKET" --key-file="$WORK/munge/munge.key" \
    --pid-file="$WORK/munge/munged.pid" --log-file="$WORK/munge/munged.log" \
    --seed-file="$WORK/munge/munge.seed" >>"$WORK/munge/munged.out" 2>&1 &
PIDS+=($!)
for _ in $(seq 50); do [ -S "$SOCKET" ] && break; sleep 0.1; done
[ -S "$SOCKET" ] || fail "munged did not start: $(cat "$WORK/munge/munged.log" 2>/dev/null)"

step "write slurm.conf"
HOST="$(hostname -s)"
CPUS="$(nproc)"
MEM_MB="$(awk '/MemTotal/ {print int($2 / 1024 * 0.8)}' /proc/meminfo)"
mkdir -p "$WORK/state" "$WORK/spool" "$WORK/out"
export SLURM_CONF="$WORK/slurm.conf"
cat > "$SLURM_CONF" <<EOF
ClusterName=deadstick
SlurmctldHost=$HOST
SlurmUser=root
SlurmdUser=root
SlurmctldPort=16817
SlurmdPort=16818
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$SOCKET
StateSaveLocation=$WORK/state
SlurmdSpoolDir=$WORK/spool
SlurmctldPidFile=$WORK/slurmctld.pid
SlurmdPidFile=$WORK/slurmd.pid
SlurmctldLogFile=$WORK/slurmctld.log
SlurmdLogFile=$WORK/slurmd.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
MpiDefault=none
ReturnToService=2
SchedulerType=sched/builtin
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
JobAcctGatherType=jobacct_gather/none
NodeName=$HOST CPUs=$CPUS RealMemory=$MEM_MB State=UNKNOWN
PartitionName=main Nodes=$HOST Default=YES MaxTime=INFINITE State=UP
EOF

step "start slurmctld and slurmd"
slurmctld -D -f "$SLURM_CONF" >"$WORK/slurmctld.out" 2>&1 &
PIDS+=($!)
slurmd -D -f "$SLURM_CONF" >"$WORK/slurmd.out" 2>&1 &
PIDS+=($!)
state=""
for _ in $(seq 120); do
    state="$(sinfo -h -o %t 2>/dev/null | head -1 || true)"
    [ "$state" = "idle" ] && break
    sleep 0.5
done
[ "$state" = "idle" ] || fail "the node is '$state', not idle: $(tail -5 "$WORK/slurmctld.log" "$WORK/slurmd.log" 2>/dev/null)"

step "submit $SCENARIO as an array of $SHARDS shards"
cat > "$WORK/shard.sh" <<EOF
#!/usr/bin/env bash
set -euo pipefail
"$ENGINE" run "$SCENARIO" --quiet --threads 1 --shard "\$SLURM_ARRAY_TASK_ID/$SHARDS" \
    --out "$WORK/out/shard\$SLURM_ARRAY_TASK_ID"
echo ok > "$WORK/out/done\$SLURM_ARRAY_TASK_ID"
EOF
chmod +x "$WORK/shard.sh"
JOB="$(sbatch --parsable --array="0-$((SHARDS - 1))" --chdir="$ROOT" --cpus-per-task=1 \
    --output="$WORK/out/task-%a.log" "$WORK/shard.sh")" || fail "sbatch refused the job"
echo "slurm-test: job $JOB"

step "wait for the array"
for _ in $(seq 1200); do
    [ -z "$(squeue -h -j "$JOB" 2>/dev/null)" ] && break
    sleep 0.5
done
[ -z "$(squeue -h -j "$JOB" 2>/dev/null)" ] || fail "job $JOB still queued or running after 10 minutes"
for i in $(seq 0 $((SHARDS - 1))); do
    [ -f "$WORK/out/done$i" ] || fail "shard $i did not finish: $(cat "$WORK/out/task-$i.log" 2>/dev/null)"
done

step "merge the shards"
dirs=()
for i in $(seq 0 $((SHARDS - 1))); do dirs+=("$WORK/out/shard$i"); done
"$ENGINE" merge "${dirs[@]}" --out "$WORK/merged" >/dev/null

step "run the same scenario in one process"
"$ENGINE" run "$SCENARIO" --quiet --threads 1 --out "$WORK/single" >/dev/null

step "compare merged and single results.json"
cmp "$WORK/merged/results.json" "$WORK/single/results.json" \
    || fail "the merged results.json differs from the single-process run"
STEP="done"
echo "slurm-test: ok: $SHARDS Slurm array tasks merged into the single-process results.json, byte for byte"
echo "slurm: 1 passed, 0 failed"
