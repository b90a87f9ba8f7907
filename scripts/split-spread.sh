#!/usr/bin/env bash
# How much of a split's ratio is the draw of its test occlusions: each data set of
# scripts/real-splits.sh split again by scripts/make-split.py with seeds 1, 2 and 3 (the
# real splits use 2007), the default model against the best of TIN and IDW on each
# (`kerrain eval`). Prints a Markdown table; needs ../shared/data.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet
S=../shared/data
sets=(
  "lone-star|$S/gh/lone_star_tls/lone_star_mls10cm.xyz|"
  "autzen|$S/gh/autzen_trim/autzen_trim_ground.xyz|"
  "topography|$S/gh/lidr_topography/topography_ground.xyz|"
  "hexbin|$S/gh/alirt_hexbin_crop/hexbin_crop_ground.xyz|"
  "nebraska|$S/nebraska_patch/nebraska_patch.xyz|--class 2"
  "jacksboro|$S/jacksboro_fault_dem/jacksboro_dem_points.xyz|--crop 740000,4046000,751000,4057000"
)
seeds=(1 2 3)
for entry in "${sets[@]}"; do
  IFS='|' read -r name file extra <<<"$entry"
  for seed in "${seeds[@]}"; do
    dir=out/split-seeds/$name-$seed
    [ -f "$dir/eval.json" ] && continue
    # shellcheck disable=SC2086
    python3 scripts/make-split.py "$file" "$dir" --seed "$seed" $extra >/dev/null
    target/release/kerrain eval --train "$dir/train.xyz" --test "$dir/test.xyz" \
      --methods adaptive,tin,idw --out "$dir/eval" >/dev/null
  done
done
python3 - "${seeds[@]}" -- "${sets[@]%%|*}" <<'PY'
import json, math, sys
args = sys.argv[1:]
seeds, names = args[:args.index("--")], args[args.index("--") + 1:]
print("| data set | " + " | ".join("split seed %s" % s for s in seeds) + " |")
print("|---|" + "---|" * len(seeds))
logs = {s: [] for s in seeds}
for name in names:
    cells = []
    for s in seeds:
        rows = {r["method"]: r for r in json.load(open("out/split-seeds/%s-%s/eval.json" % (name, s)))["methods"]}
        r = rows["adaptive"]["mse"] / min(rows["tin"]["mse"], rows["idw"]["mse"])
        ro = rows["adaptive"]["mse_occluded"] / min(rows["tin"]["mse_occluded"], rows["idw"]["mse_occluded"])
        logs[s].append(math.log(r))
        cells.append("%.3f / %.3f (%.3f)" % (r, ro, rows["adaptive"]["cover2"]))
    print("| %s | %s |" % (name, " | ".join(cells)))
print("| geometric mean | %s |" % " | ".join("%.3f" % math.exp(sum(v) / len(v)) for v in logs.values()))
PY
echo
echo "Each cell: MSE ratio to the best of TIN and IDW at all / at occluded test points (2-sigma"
echo "coverage with noise)."
