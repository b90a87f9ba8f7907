#!/usr/bin/env bash
# Every method on the shared real splits with `kerrain eval`; writes docs/results/real.md and
# docs/results/real-{lone-star,autzen}.{md,json}. Needs ../shared/data.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet
target/release/kerrain eval --train ../shared/data/gh/lone_star_tls/split/train.xyz \
  --test ../shared/data/gh/lone_star_tls/split/test.xyz --out docs/results/real-lone-star >/dev/null
target/release/kerrain eval --train ../shared/data/gh/autzen_trim/split/train.xyz \
  --test ../shared/data/gh/autzen_trim/split/test.xyz --out docs/results/real-autzen >/dev/null
{
  echo "# Every method on the shared real splits"
  echo
  echo "Made by \`scripts/real-splits.sh\`: \`kerrain eval\` with default settings (sparse solver, taper"
  echo "R = 3 sigma_max, sigma bounds from the point spacing); each table's first line is its command."
  echo "Coverage and NLPD include the learned measurement noise; baselines have no variance. \`adaptive\`"
  echo "is the experimental two-scale model (docs/MODEL.md); the issue-4 model is not built yet."
  echo
  echo "## lone-star (terrestrial laser scan, 10 cm lowest-point reduction)"
  echo
  cat docs/results/real-lone-star.md
  echo
  echo "## autzen (airborne lidar, ground class)"
  echo
  cat docs/results/real-autzen.md
} > docs/results/real.md
cat docs/results/real.md
