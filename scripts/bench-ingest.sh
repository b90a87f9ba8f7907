#!/usr/bin/env bash
# Streaming read + multi-level surface reduction of a generated 20 M-point LAZ (laspy writes
# it: a 100 x 100 m tilted plane (1 M cells of 0.1 m, 20 points each) with 5 % "canopy" points 2-15 m up). Prints wall time,
# points/s and peak RSS of `kerrain reduce` at two chunk sizes: memory follows the chunk and
# the reduced grid, not the input. Usage: scripts/bench-ingest.sh [POINTS]
set -euo pipefail
cd "$(dirname "$0")/.."
n=${1:-20000000}
cargo build --release --quiet
dir=out/bench-ingest
mkdir -p "$dir"
laz=$dir/points-$n.laz
if [ ! -f "$laz" ]; then
  python3 - "$laz" "$n" <<'PY'
import sys
import laspy
import numpy as np
path, n = sys.argv[1], int(sys.argv[2])
rng = np.random.default_rng(0)
h = laspy.LasHeader(point_format=1, version="1.2")
h.scales = [0.001] * 3
h.offsets = [500000.0, 4000000.0, 0.0]
las = laspy.LasData(h)
x = rng.uniform(0, 100, n)
y = rng.uniform(0, 100, n)
z = 0.02 * x + 0.01 * y + rng.normal(0, 0.02, n)
canopy = rng.random(n) < 0.05
z[canopy] += rng.uniform(2, 15, canopy.sum())
las.x, las.y, las.z = x + 500000.0, y + 4000000.0, z
las.write(path)
PY
fi
echo "input: $laz ($(du -m "$laz" | cut -f1) MB, $n points)"
for chunk in 65536 1048576; do
  /usr/bin/time -f "%e %M" -o "$dir/time" target/release/kerrain reduce "$laz" --cell 0.1 \
    --level-gap 0.5 --chunk "$chunk" --out "$dir/reduced.xyz" 2>"$dir/log"
  read -r wall rss <"$dir/time"
  cells=$(grep -v '^#' "$dir/reduced.xyz" | wc -l)
  awk -v n="$n" -v w="$wall" -v r="$rss" -v c="$chunk" -v cells="$cells" 'BEGIN {
    printf "chunk %8d: wall %.1f s, %.2f M points/s, peak RSS %d MB, %d cells out\n", c, w, n / w / 1e6, r / 1024, cells }'
done
