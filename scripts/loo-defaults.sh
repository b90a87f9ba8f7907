#!/usr/bin/env bash
# Leave-one-dataset-out choice of the default model's tuned `[two_scale]` keys: for each key
# and candidate value, `kerrain eval --methods adaptive` on every real split (the other keys
# at their defaults); then, for each split, the value with the best score on the other five
# splits is scored on it (scripts/loo-summary.py). Keys that move the mean are scored by the
# geometric mean of the MSE ratios; keys of the variances only (`covered`, `variance_floor`,
# `disagreement_groups`, `largest_variance_gap`) by the mean distance of the held-out
# coverage from 0.95 and, from the same runs, by the mean NLPD.
# Writes out/loo/<key>/<value>/<split>.json (kept: a rerun evaluates only what is missing)
# and docs/results/loo-defaults.md. Needs ../shared/data and the splits of
# scripts/real-splits.sh.
# Usage: scripts/loo-defaults.sh            every key below, into docs/results/loo-defaults.md
#        scripts/loo-defaults.sh KEY V...   one key's tables (one per criterion) on standard output
set -euo pipefail
cd "$(dirname "$0")/.."
[ -n "${KERRAIN:-}" ] || cargo build --release --quiet
k=${KERRAIN:-target/release/kerrain}
S=../shared/data
splits=(
  "lone-star|$S/gh/lone_star_tls/split" "autzen|$S/gh/autzen_trim/split"
  "topography|out/splits/topography" "hexbin|out/splits/hexbin"
  "nebraska|out/splits/nebraska" "jacksboro|out/splits/jacksboro"
)
# key|criterion|candidates (the default among them)
keys=(
  "block|mse|3 4.5 6 9 12"
  "max_weight|mse|0.25 0.5 0.75 1"
  "covered|cover|0.9 0.93 0.95 0.97"
  "covered|nlpd|0.9 0.93 0.95 0.97"
  "taper_factor|mse|0.75 1 1.25 1.5 2"
  "largest_gap|mse|0.03 0.06 0.12 0.16 0.2 0.25 0.3"
  "largest_variance_gap|cover|0.03 0.06 0.12 0.2"
  "largest_variance_gap|nlpd|0.03 0.06 0.12 0.2"
  "variance_floor|cover|0.001 0.003 0.01 0.03"
  "variance_floor|nlpd|0.001 0.003 0.01 0.03"
  "disagreement_groups|cover|1 2 4 8"
  "disagreement_groups|nlpd|1 2 4 8"
)
one_key() {
  local key=$1 by=$2
  shift 2
  for v in "$@"; do
    local dir=out/loo/$key/$v
    mkdir -p "$dir"
    printf '[two_scale]\n%s = %s\n' "$key" "$v" >"$dir/config.toml"
    for entry in "${splits[@]}"; do
      IFS='|' read -r name data <<<"$entry"
      [ -f "$dir/$name.json" ] && continue
      "$k" eval --train "$data/train.xyz" --test "$data/test.xyz" --methods adaptive \
        --config "$dir/config.toml" --out "$dir/$name" >/dev/null
    done
  done
  python3 scripts/loo-summary.py out/loo "$key" "$by" "$@"
}
if [ $# -gt 0 ]; then
  key=$1
  shift
  # Every criterion the key is listed with (mse when it is not listed).
  criteria=()
  for entry in "${keys[@]}"; do
    IFS='|' read -r name criterion _ <<<"$entry"
    [ "$name" = "$key" ] && criteria+=("$criterion")
  done
  [ ${#criteria[@]} -gt 0 ] || criteria=(mse)
  for by in "${criteria[@]}"; do
    one_key "$key" "$by" "$@"
    echo
  done
  exit
fi
{
  echo "# Leave-one-dataset-out: the default model's tuned keys"
  echo
  echo "Made by \`scripts/loo-defaults.sh\`: one \`[two_scale]\` key at a time, the others at"
  echo "their defaults. Ratio: the default model's MSE over the best of TIN, IDW and the"
  echo "stationary GP on the split (all test points / occluded ones); cover 2σ and NLPD with"
  echo "the learned noise, as in docs/results/real.md."
  for entry in "${keys[@]}"; do
    IFS='|' read -r key by values <<<"$entry"
    echo
    # shellcheck disable=SC2086
    one_key "$key" "$by" $values
  done
} >docs/results/loo-defaults.md.tmp
mv docs/results/loo-defaults.md.tmp docs/results/loo-defaults.md
cat docs/results/loo-defaults.md
