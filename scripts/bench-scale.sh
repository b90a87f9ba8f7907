#!/usr/bin/env bash
# The staged pipeline's cost against the map's size: for each scale S (default 1 4 10;
# `kerrain synth campus --scale S`, 530,000 x S points over S times the area), the campus
# job (pipelines/campus.toml, extent = the scene) run as `kerrain plan`, `learn`,
# `tiles --shard I/N` for every shard one after the other, and `stitch`, with N = 1 and N = 4.
# Prints one markdown row per stage: S, N, wall s, CPU s (user + sys), peak RSS MB (the
# largest of the stage's processes), reduced points, CPU µs per reduced point.
#
#   scripts/bench-scale.sh [S ...]       (KERRAIN: the binary, default target/release/kerrain;
#                                         SHARDS: the shard counts, default "1 4")
set -euo pipefail
cd "$(dirname "$0")/.."
K=$(realpath "${KERRAIN:-target/release/kerrain}")
scales=("$@")
[ ${#scales[@]} -gt 0 ] || scales=(1 4 10)
W=$(mktemp -d /tmp/kerrain-bench-scale.XXXXXX)
trap 'rm -rf "$W"' EXIT
measure() { # appends "wall cpu rss_kb" of one command to $W/m
  /usr/bin/time -f "%e %U %S %M" -o "$W/t" "$@" 2>>"$W/log" >/dev/null
  awk '{print $1, $2 + $3, $4}' "$W/t" >> "$W/m"
}
echo "| S | N | stage | wall s | CPU s | peak RSS MB | reduced points | CPU µs / point |"
echo "|---|---|---|---|---|---|---|---|"
for s in "${scales[@]}"; do
  "$K" synth campus --scale "$s" --out "$W/campus-$s" 2>>"$W/log"
  read -r width depth < <(head -1 "$W/campus-$s/points.xyz" | sed -E 's/.* over ([0-9]+) x ([0-9]+) m.*/\1 \2/')
  sed -e "s|../out/campus/points.xyz|$W/campus-$s/points.xyz|" \
      -e "s|extent = .*|extent = [0.0, 0.0, $width.0, $depth.0]|" pipelines/campus.toml > "$W/job-$s.toml"
  for n in ${SHARDS:-1 4}; do
    out="$W/out-$s-$n"
    for stage in plan learn tiles stitch; do
      : > "$W/m"
      if [ "$stage" = tiles ]; then
        for i in $(seq 0 $((n - 1))); do measure "$K" tiles "$W/job-$s.toml" --out "$out" --shard "$i/$n"; done
      else
        measure "$K" "$stage" "$W/job-$s.toml" --out "$out"
      fi
      points=$(python3 -c "import json,sys; print(json.load(open(sys.argv[1]))['points'])" "$out/plan/manifest.json")
      awk -v s="$s" -v n="$n" -v st="$stage" -v p="$points" \
        '{w += $1; c += $2; if ($3 > r) r = $3} END {printf "| %s | %s | %s | %.1f | %.1f | %.0f | %d | %.1f |\n", s, n, st, w, c, r / 1024, p, c / p * 1e6}' "$W/m"
    done
  done
done
