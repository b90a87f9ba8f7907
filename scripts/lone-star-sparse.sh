#!/usr/bin/env bash
# kerrain predict on the full lone-star split (33,792 training, 15,701 test points) in one
# process, sparse solver, default settings: wall time, peak RSS, test MSE per method.
# Writes docs/results/lone-star-sparse.md. Needs ../shared/data and numpy.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet
split=../shared/data/gh/lone_star_tls/split
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
out=docs/results/lone-star-sparse.md
{
  echo "# kerrain predict on the lone-star split, one process"
  echo
  echo "Made by \`scripts/lone-star-sparse.sh\`: \`kerrain predict --train $split/train.xyz --at $split/test.xyz --method M\`"
  echo "(default: sparse solver, taper R = 3 sigma_max, local-conditioning variances), timed by GNU time."
  echo "MSE at all 15,701 test points. These are the paper's methods with its defaults on real lidar."
  echo
  echo "| method | wall (s) | peak RSS (MB) | test MSE (m²) | taper radius (m) | nnz/row |"
  echo "|---|---|---|---|---|---|"
} > "$out"
for m in bounded-linear standard tin; do
  /usr/bin/time -f "%e %M" -o "$tmp/time" target/release/kerrain predict --train "$split/train.xyz" --at "$split/test.xyz" --out "$tmp/$m.txt" --method "$m"
  read -r wall rss < "$tmp/time"
  mse=$(python3 scripts/points.py mse "$tmp/$m.txt" "$split/test.xyz" | xargs printf "%.4f")
  taper=$(grep -o 'taper radius [0-9.]*' "$tmp/$m.txt" | awk '{printf "%.3f", $3}' || true)
  nnz=$(grep -o 'nnz/row [0-9.]*' "$tmp/$m.txt" | awk '{print $2}' || true)
  echo "| $m | $wall | $((rss / 1024)) | $mse | ${taper:-—} | ${nnz:-—} |" >> "$out"
done
# 50,000 synthetic lidar-like points (2 pts/m²), 10,000 random queries.
target/release/kerrain synth surface --points 50000 --density 2 --noise 0.03 --seed 5 --out "$tmp/s50k"
python3 -c "
import numpy as np
rng = np.random.default_rng(5); side = np.ceil(np.sqrt(50000)) / np.sqrt(2)
np.savetxt('$tmp/q50k', rng.uniform(0, side, (10000, 2)), fmt='%.3f')"
/usr/bin/time -f "%e %M" -o "$tmp/time" target/release/kerrain predict --train "$tmp/s50k/train.xyz" --at "$tmp/q50k" --out "$tmp/s50k.txt" --method bounded-linear
read -r wall rss < "$tmp/time"
{
  echo
  echo "50,000 synthetic points: \`kerrain synth surface --points 50000 --density 2 --noise 0.03 --seed 5\`,"
  echo "10,000 uniform random queries, \`--method bounded-linear\`: wall $wall s, peak RSS $((rss / 1024)) MB,"
  echo "$(grep -c -v '^#' "$tmp/s50k.txt") predictions, $(grep -v '^#' "$tmp/s50k.txt" | awk '$3 != $3 || $4 != $4' | wc -l) NaN."
} >> "$out"
cat "$out"
