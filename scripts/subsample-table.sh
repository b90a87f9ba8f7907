#!/usr/bin/env bash
# Hyperparameters learned on a seeded subset (stationary.max_points) vs on every point:
# the stationary GP on a 10 m x 10 m crop of the lone-star split (train/test points inside),
# sparse solver. Writes docs/results/subsample.md. Needs ../shared/data and numpy.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet
split=../shared/data/gh/lone_star_tls/split
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
python3 scripts/points.py crop "$split" 515378.6 4918348.4 10 "$tmp/"
n=$(grep -vc '^#' "$tmp/train.xyz")
out=docs/results/subsample.md
{
  echo "# Learning hyperparameters on a subset"
  echo
  echo "Made by \`scripts/subsample-table.sh\`: \`kerrain predict --method standard\` (sparse solver) on the"
  echo "lone-star split's $n training points inside a 10 m square at (515378.6, 4918348.4), MSE at the test"
  echo "points in that square; \`stationary.max_points\` = k learns on a seeded subset of k points (all when"
  echo "k >= $n). Learning time is part of the wall time."
  echo
  echo "| max_points | wall (s) | signal_var | l1 (m) | l2 (m) | noise_var | test MSE |"
  echo "|---|---|---|---|---|---|---|"
} > "$out"
for k in 250 500 1000 2000 $n; do
  printf '[stationary]\nmax_points = %s\n' "$k" > "$tmp/c.toml"
  /usr/bin/time -f "%e" -o "$tmp/t" target/release/kerrain predict --train "$tmp/train.xyz" --at "$tmp/test.xyz" --out "$tmp/o" --method standard --config "$tmp/c.toml"
  h=$(grep '^# hyperparameters' "$tmp/o" | awk '{printf "%.4g | %.4g | %.4g | %.4g", $4, $6, $7, $9}')
  mse=$(python3 scripts/points.py mse "$tmp/o" "$tmp/test.xyz")
  echo "| $k | $(cat "$tmp/t") | $h | $mse |" >> "$out"
done
cat "$out"
