#!/usr/bin/env bash
# Leave-one-dataset-out choice of the default model's block size (`two_scale.block`, in
# spacings): `kerrain eval --methods adaptive` on every real split for each candidate,
# then, for each split, the candidate with the best geometric-mean MSE ratio on the other
# splits is scored on it (scripts/loo-summary.py). Writes out/loo/<block>/<split>.json and
# docs/results/loo-defaults.md. Needs ../shared/data and the splits of scripts/real-splits.sh.
# Usage: scripts/loo-defaults.sh [BLOCKS...]   (default: 3 4.5 6 9 12)
set -euo pipefail
cd "$(dirname "$0")/.."
[ -n "${KERRAIN:-}" ] || cargo build --release --quiet
k=${KERRAIN:-target/release/kerrain}
S=../shared/data
blocks=("$@"); [ ${#blocks[@]} -gt 0 ] || blocks=(3 4.5 6 9 12)
splits=(
  "lone-star|$S/gh/lone_star_tls/split" "autzen|$S/gh/autzen_trim/split"
  "topography|out/splits/topography" "hexbin|out/splits/hexbin"
  "nebraska|out/splits/nebraska" "jacksboro|out/splits/jacksboro"
)
for b in "${blocks[@]}"; do
  mkdir -p "out/loo/$b"
  printf '[two_scale]\nblock = %s\n' "$b" >"out/loo/$b/config.toml"
  for entry in "${splits[@]}"; do
    IFS='|' read -r name dir <<<"$entry"
    [ -f "out/loo/$b/$name.json" ] && continue
    "$k" eval --train "$dir/train.xyz" --test "$dir/test.xyz" --methods adaptive \
      --config "out/loo/$b/config.toml" --out "out/loo/$b/$name" >/dev/null
  done
done
python3 scripts/loo-summary.py out/loo "${blocks[@]}" >docs/results/loo-defaults.md
cat docs/results/loo-defaults.md
