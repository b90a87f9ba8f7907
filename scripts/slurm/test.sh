#!/usr/bin/env bash
# The staged pipeline on a real Slurm: a one-node cluster on 127.0.0.1 started here
# (Debian's slurmctld, slurmd, slurm-client and munge, installed when missing; a private
# munge socket, ports 16817/16818, state in a temporary directory; the daemons run with -D
# in the background and are stopped by their PIDs).
#
#   1. `kerrain run` of a campus job with >= 16 tiles: the reference rasters.
#   2. scripts/slurm/submit.sh JOB 4: plan -> learn -> a 4-task array of `kerrain tiles` ->
#      stitch (sbatch --dependency=afterok); the rasters byte-identical to the reference.
#   3. The tiles removed, the array submitted again and two of its tasks cancelled with
#      scancel while they run: `kerrain stitch` refuses (exit 1, names the missing tiles
#      and their shards, writes nothing); the array resubmitted, stitched again, the
#      rasters byte-identical once more.
#
#   scripts/slurm/test.sh target/release/kerrain
set -euo pipefail
K=$(realpath "${1:-target/release/kerrain}")
here=$(cd "$(dirname "$0")" && pwd)
export PATH="$PATH:/usr/sbin:/sbin"
if ! command -v slurmctld >/dev/null || ! command -v sbatch >/dev/null || ! command -v munged >/dev/null; then
  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq slurmctld slurmd slurm-client munge) >/dev/null
fi
start=$(date +%s)
W=$(mktemp -d /tmp/kerrain-slurm.XXXXXX)
pids=()
stop() {
  for p in "${pids[@]}"; do kill "$p" 2>/dev/null || true; done
  for p in "${pids[@]}"; do
    for _ in $(seq 50); do kill -0 "$p" 2>/dev/null || break; sleep 0.1; done
  done
  rm -rf "$W"
}
trap stop EXIT
mkdir -p "$W/spool" "$W/state" "$W/log"
munged --socket="$W/munge.sock" --pid-file="$W/munged.pid" --log-file="$W/log/munged.log" \
  --seed-file="$W/munge.seed" --force
pids+=("$(cat "$W/munged.pid")")
H=$(hostname -s)
cat > "$W/slurm.conf" <<CONF
ClusterName=kerraintest
SlurmctldHost=$H(127.0.0.1)
SlurmctldPort=16817
SlurmdPort=16818
AuthType=auth/munge
AuthInfo=socket=$W/munge.sock
SlurmUser=root
SlurmdUser=root
StateSaveLocation=$W/state
SlurmdSpoolDir=$W/spool
SlurmctldPidFile=$W/slurmctld.pid
SlurmdPidFile=$W/slurmd.pid
SlurmctldLogFile=$W/log/ctld.log
SlurmdLogFile=$W/log/d.log
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
SelectType=select/cons_tres
SelectTypeParameters=CR_Core
ReturnToService=2
MpiDefault=none
NodeName=$H NodeAddr=127.0.0.1 CPUs=$(nproc) RealMemory=4000 State=UNKNOWN
PartitionName=main Nodes=$H Default=YES MaxTime=INFINITE State=UP
CONF
export SLURM_CONF="$W/slurm.conf"
setsid slurmctld -D -f "$SLURM_CONF" > "$W/log/ctld.out" 2>&1 &
pids+=("$!")
setsid slurmd -D -f "$SLURM_CONF" > "$W/log/d.out" 2>&1 &
pids+=("$!")
for _ in $(seq 100); do
  [ "$(sinfo -h -o %T 2>/dev/null | head -1)" = idle ] && break
  sleep 0.2
done
[ "$(sinfo -h -o %T | head -1)" = idle ] || { cat "$W"/log/*; echo "slurm: the node did not come up" >&2; exit 1; }
echo "slurm: one-node cluster up in $(($(date +%s) - start)) s"

# A campus job with 18 tiles (6 x 3 of 12 m at 0.1 m).
"$K" synth campus --scale 0.05 --out "$W/campus" 2>/dev/null
cat > "$W/job.toml" <<JOB
[input]
path = "campus/points.xyz"
[mls]
level_gap = 0.5
[output]
dir = "out"
resolution = 0.1
crs = "EPSG:32632"
[tiling]
core = 12.0
JOB
t=$(date +%s)
"$K" run "$W/job.toml" --out "$W/reference" 2>"$W/log/run.err"
tiles=$(python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['tiles'])" "$W/reference/report.json")
echo "slurm: kerrain run: $tiles tiles in $(($(date +%s) - t)) s"
[ "$tiles" -ge 16 ] || { echo "slurm: need >= 16 tiles, got $tiles" >&2; exit 1; }
same() {
  for f in elevation.tif variance.tif; do
    cmp "$W/reference/$f" "$W/staged/$f" || { echo "slurm: $f differs from kerrain run ($1)" >&2; exit 1; }
  done
  echo "slurm: rasters byte-identical to kerrain run ($1)"
}
logs() { tail -n 5 "$W"/slurm-*.out >&2 || true; }

# 2. The four stages as dependent Slurm jobs.
t=$(date +%s)
cd "$W"
ids=$(WAIT=1 KERRAIN="$K" OUT="$W/staged" "$here/submit.sh" "$W/job.toml" 4) || { logs; exit 1; }
echo "slurm: plan, learn, 4-task array, stitch (jobs $ids) in $(($(date +%s) - t)) s"
same "submit.sh JOB 4"

# 3. Two array tasks cancelled while they run.
before=$(readlink "$W/staged/.current")
rm -f "$W"/staged/tiles/*.bin "$W"/staged/shards/*
array=$(sbatch --parsable --array=0-3 --job-name=kerrain-tiles \
  --wrap "$(printf %q "$K") tiles $W/job.toml --out $W/staged --threads 1")
cancelled=()
for _ in $(seq 600); do
  # Running, and past their start: each has written its shard record (task k is shard k).
  mapfile -t running < <(squeue -h -r -t R -j "$array" -o %i |
    while read -r id; do [ -f "$W/staged/shards/${id#*_}-of-4.json" ] && echo "$id"; done)
  if [ "${#running[@]}" -ge 2 ]; then
    cancelled=("${running[@]:0:2}")
    scancel "${cancelled[@]}"
    break
  fi
  sleep 0.1
done
[ "${#cancelled[@]}" = 2 ] || { echo "slurm: two tasks never ran at once" >&2; exit 1; }
for _ in $(seq 600); do
  [ -z "$(squeue -h -r -j "$array" -o %i)" ] && break
  sleep 0.2
done
# A cancelled task's process may outlive its place in the queue for a moment: wait until no
# worker holds the output directory's (shared) lock.
for _ in $(seq 300); do
  flock -n -x "$W/staged/.kerrain.lock" true && break
  sleep 0.2
done
echo "slurm: cancelled ${cancelled[*]} while running"
"$K" status "$W/job.toml" --out "$W/staged"
set +e
"$K" stitch "$W/job.toml" --out "$W/staged" 2>"$W/stitch.err"
code=$?
set -e
cat "$W/stitch.err"
[ "$code" = 1 ] || { echo "slurm: stitch after cancelled tasks exited $code, expected 1" >&2; exit 1; }
grep -q "tiles missing or stale" "$W/stitch.err" && grep -q "shard [0-3]/4 (started, not finished)" "$W/stitch.err" \
  || { echo "slurm: stitch did not name the missing tiles and their shards" >&2; exit 1; }
[ "$(readlink "$W/staged/.current")" = "$before" ] || { echo "slurm: the refused stitch changed the output set" >&2; exit 1; }
echo "slurm: stitch refused and wrote nothing"

# The array resubmitted (only the missing tiles are computed), then stitched.
t=$(date +%s)
array=$(sbatch --parsable --array=0-3 --job-name=kerrain-tiles \
  --wrap "$(printf %q "$K") tiles $W/job.toml --out $W/staged --threads 1")
sbatch --parsable --wait --dependency="afterok:$array" --job-name=kerrain-stitch \
  --wrap "$(printf %q "$K") stitch $W/job.toml --out $W/staged" >/dev/null || { logs; exit 1; }
echo "slurm: array resubmitted and stitched in $(($(date +%s) - t)) s"
same "after two cancelled tasks and a resubmitted array"
echo "slurm: all passed in $(($(date +%s) - start)) s"
