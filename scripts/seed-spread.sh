#!/usr/bin/env bash
# How much of the default model's figures on the real splits is the draw of its artificial
# gaps: `kerrain eval --methods adaptive` on each split (as in scripts/real-splits.sh) with
# `two_scale.gap_seed` = 0 (the default), 100 and 200, ratios against the best baseline of
# docs/results/real-<split>.json. Prints a Markdown table; needs ../shared/data and the splits
# scripts/real-splits.sh makes.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet
S=../shared/data
names=(lone-star autzen topography hexbin nebraska jacksboro)
dirs=($S/gh/lone_star_tls/split $S/gh/autzen_trim/split out/splits/topography out/splits/hexbin
  out/splits/nebraska out/splits/jacksboro)
seeds=(0 100 200)
for seed in "${seeds[@]}"; do
  out=out/seeds/$seed
  mkdir -p "$out"
  printf '[two_scale]\ngap_seed = %s\n' "$seed" >"$out/model.toml"
  for k in "${!names[@]}"; do
    target/release/kerrain eval --train "${dirs[$k]}/train.xyz" --test "${dirs[$k]}/test.xyz" \
      --methods adaptive --config "$out/model.toml" --out "$out/${names[$k]}" >/dev/null
  done
done
python3 - "${seeds[@]}" -- "${names[@]}" <<'PY'
import json, math, sys
args = sys.argv[1:]
seeds, names = args[:args.index("--")], args[args.index("--") + 1:]
print("| gap_seed | " + " | ".join(names) + " | geometric mean |")
print("|---|" + "---|" * (len(names) + 1))
for seed in seeds:
    cells, logs, logs_occ = [], [], []
    for name in names:
        base = {r["method"]: r for r in json.load(open("docs/results/real-%s.json" % name))["methods"]}
        ours = json.load(open("out/seeds/%s/%s.json" % (seed, name)))["methods"][0]
        best = min(base[m]["mse"] for m in ("tin", "idw", "standard"))
        best_occ = min(base[m]["mse_occluded"] for m in ("tin", "idw", "standard"))
        r, ro = ours["mse"] / best, ours["mse_occluded"] / best_occ
        logs.append(math.log(r))
        logs_occ.append(math.log(ro))
        cells.append("%.3f / %.3f (%.3f)" % (r, ro, ours["cover2"]))
    gm = lambda v: math.exp(sum(v) / len(v))
    print("| %s | %s | %.3f / %.3f |" % (seed, " | ".join(cells), gm(logs), gm(logs_occ)))
PY
echo
echo "Each cell: MSE ratio at all / at occluded test points (2-sigma coverage with noise)."
