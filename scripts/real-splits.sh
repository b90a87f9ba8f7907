#!/usr/bin/env bash
# Every method on the real splits with `kerrain eval`: the two shared splits and our own
# seeded splits of four more shared data sets (scripts/make-split.py, into out/splits/).
# Writes docs/results/real.md and docs/results/real-<name>.{md,json}. Needs ../shared/data.
# `--reuse`: keep the evaluations already written, only rebuild the tables.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet
S=../shared/data
python3 scripts/make-split.py $S/gh/lidr_topography/topography_ground.xyz out/splits/topography
python3 scripts/make-split.py $S/gh/alirt_hexbin_crop/hexbin_crop_ground.xyz out/splits/hexbin
python3 scripts/make-split.py $S/nebraska_patch/nebraska_patch.xyz out/splits/nebraska --class 2
python3 scripts/make-split.py $S/jacksboro_fault_dem/jacksboro_dem_points.xyz out/splits/jacksboro \
  --crop 740000,4046000,751000,4057000
splits=(
  "lone-star|$S/gh/lone_star_tls/split|terrestrial laser scan, 10 cm lowest-point reduction (shared split)"
  "autzen|$S/gh/autzen_trim/split|airborne lidar, ground class (shared split)"
  "topography|out/splits/topography|airborne lidar, lidR Topography.laz ground class (our split)"
  "hexbin|out/splits/hexbin|airborne ladar, PDAL hexbin-crop ground class (our split)"
  "nebraska|out/splits/nebraska|airborne lidar, laspy test tile ground class (our split)"
  "jacksboro|out/splits/jacksboro|SRTM 3\" DEM cell centres, 11 x 11 km crop (our split)"
)
reuse=${1:-}
for entry in "${splits[@]}"; do
  IFS='|' read -r name dir _ <<<"$entry"
  [ "$reuse" = --reuse ] && [ -f "out/splits/uncalibrated-$name.json" ] && continue
  target/release/kerrain eval --train "$dir/train.xyz" --test "$dir/test.xyz" \
    --out "docs/results/real-$name" >/dev/null
  # Calibration before/after: the same model with the fine GP's own variances.
  target/release/kerrain eval --train "$dir/train.xyz" --test "$dir/test.xyz" --methods adaptive \
    --config configs/uncalibrated.toml --out "out/splits/uncalibrated-$name" >/dev/null
done
{
  echo "# Every method on the real splits"
  echo
  echo "Made by \`scripts/real-splits.sh\`: \`kerrain eval\` with default settings (sparse solver, taper"
  echo "R = 3 sigma_max, sigma bounds from the point spacing) on every split; each table's first line is"
  echo "its command. Coverage and NLPD include the learned measurement noise; baselines have no variance."
  echo "\`adaptive\` is the default model (docs/MODEL.md, \"The default model\")."
  echo
  echo "## Summary: the default model against the best baseline"
  echo
  python3 scripts/real-summary.py docs/results "${splits[@]%%|*}"
  echo
  echo "Ratio = the default model's MSE / the best of TIN, IDW and the stationary GP on that split"
  echo "(the issue's target: geometric mean <= 0.9, no split above 1.0). Each split is one draw of"
  echo "test occlusions (4 shadow wedges and 2 rectangles) and the model one draw of artificial gaps:"
  echo "both move single ratios far (autzen 0.52-3.27 over four draws of its test occlusions;"
  echo "docs/results/whole-map.md, \"How much is the draw\", where \`scripts/loo-draws.sh\` scores the"
  echo "model left one dataset out over four draws of each: 0.894 / 0.922, 6 of 24 splits above 1.0)."
  echo "Jacksboro (an SRTM DEM, 75 m cells) is the one above 1.0: one of its six test occlusions, a"
  echo "wedge over terrain higher than its edges, holds 70 % of the default model's squared error there"
  echo "(scripts/occlusion-regions.py), while on its own artificial gaps the bent TIN beats TIN in every"
  echo "distance bin; split again with seeds 1-3 the same data give 0.85-1.13"
  echo "(scripts/split-spread.sh). Autzen's test shadows lie on the river bank, where errors"
  echo "grow faster with the distance to the data than on the artificial gaps spread over the whole area:"
  echo "variances calibrated per group of the TIN-trend disagreement alone cover too little there; with"
  echo "one line through all of a bin's errors as a floor under them (docs/MODEL.md, the default model,"
  echo "6) they cover what the table gives."
  echo
  echo "## Calibration: 2-sigma coverage (with noise) before and after"
  echo
  echo "Before: the same means with the fine GP's (Bounded Linear's) own variances"
  echo "(\`--config configs/uncalibrated.toml\`); after: the default, variances from the errors measured on"
  echo "artificial gaps (docs/MODEL.md). Target 0.90-0.98 per split, 0.93-0.97 mean."
  echo
  python3 scripts/real-summary.py --calibration docs/results out/splits "${splits[@]%%|*}"
  for entry in "${splits[@]}"; do
    IFS='|' read -r name _ what <<<"$entry"
    echo
    echo "## $name ($what)"
    echo
    cat "docs/results/real-$name.md"
  done
} >docs/results/real.md
cat docs/results/real.md
