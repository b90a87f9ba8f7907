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
  echo "(the target: geometric mean <= 1.0, no split above 1.2). Jacksboro is the hard one: an"
  echo "SRTM DEM (75 m cells, ridges), where the coarse trend's 6-spacing (450 m) block medians flatten"
  echo "the relief, and the best coarse weight differs widely between groups of artificial gaps (from"
  echo "-0.37 to 3.2 in one distance bin): the pooled least-squares weight gave 1.40 here, the median"
  echo "over gap groups 1.20; the weights now minimise the geometric mean over groups of the error"
  echo "relative to TIN's, and TIN bent by the coarse trend's curvature (docs/MODEL.md, the default"
  echo "model, 4) takes its random test points from TIN's 72.7 to 47.7. Autzen's"
  echo "test shadows lie on the river bank, where errors grow faster with the distance to the data than"
  echo "on the artificial gaps spread over the whole area: variances calibrated per group of the"
  echo "TIN-trend disagreement alone cover 0.827 of its test points; with one line through all of a"
  echo "bin's errors as a floor under them (docs/MODEL.md, the default model, 6) 0.914"
  echo "(docs/results/whole-map.md)."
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
