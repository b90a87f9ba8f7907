#!/usr/bin/env bash
# Submits a kerrain job to Slurm as four dependent jobs over one output directory on a
# shared file system: plan -> learn -> an array of N `kerrain tiles` tasks (each takes its
# shard from SLURM_ARRAY_TASK_ID / SLURM_ARRAY_TASK_COUNT) -> stitch, chained with
# --dependency=afterok. Prints the four job ids (plan learn tiles stitch) on one line.
#
#   scripts/slurm/submit.sh JOB N
#
# Environment: KERRAIN (the binary; default `kerrain` on PATH), OUT (output directory,
# default the job's output.dir), THREADS (threads per task, default 1), SBATCH_ARGS (extra
# sbatch arguments for every job, e.g. "--partition=main"), WAIT=1 (block until the stitch
# job ends and exit with its code).
set -euo pipefail
if [ $# -ne 2 ] || ! [ "$2" -ge 1 ] 2>/dev/null; then
  echo "usage: $0 JOB N   (N >= 1 array tasks for the tiles stage)" >&2
  exit 2
fi
job=$(realpath "$1")
n=$2
k=$(printf %q "${KERRAIN:-kerrain}")
args=$(printf %q "$job")
if [ -n "${OUT:-}" ]; then
  args="$args --out $(printf %q "$(realpath -m "$OUT")")"
fi
threads="--threads ${THREADS:-1}"
# shellcheck disable=SC2086
submit() { sbatch --parsable ${SBATCH_ARGS:-} "$@"; }
plan=$(submit --job-name=kerrain-plan --wrap "$k plan $args")
learn=$(submit --job-name=kerrain-learn --dependency="afterok:$plan" --wrap "$k learn $args $threads")
tiles=$(submit --job-name=kerrain-tiles --dependency="afterok:$learn" --array="0-$((n - 1))" \
  --wrap "$k tiles $args $threads")
wait=()
if [ "${WAIT:-0}" = 1 ]; then wait=(--wait); fi
echo "submitted: plan $plan, learn $learn, tiles $tiles (array of $n)" >&2
stitch=$(submit "${wait[@]}" --job-name=kerrain-stitch --dependency="afterok:$tiles" \
  --kill-on-invalid-dep=yes --wrap "$k stitch $args $threads")
echo "$plan $learn $tiles $stitch"
