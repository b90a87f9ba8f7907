#!/usr/bin/env bash
# The default map job on `kerrain synth campus --scale S` (10 cm, `[mls] level_gap = 0.5`),
# its variance scored against the scene's truth by scripts/truth-calibration.py, once per
# stationary learning seed (`stationary.seed`; 0 is the default): how much of the figures is
# the draw of the 1000 points the hyperparameters are learned on. Prints a Markdown table.
# Usage: scripts/campus-truth.sh SCALE [SEED...]   (default seeds: 0 1 2). Needs tifffile and
# imagecodecs (the rasters use the floating-point predictor). OVERHANG_RADIUS=R sets
# `mls.overhang_radius` (0: keep the points over other surfaces); COVERED=C sets
# `two_scale.covered` in the model preset, TWO_SCALE="KEY = V; KEY = V" any `[two_scale]` keys.
set -euo pipefail
cd "$(dirname "$0")/.."
scale=$1
shift
seeds=("$@")
[ ${#seeds[@]} -gt 0 ] || seeds=(0 1 2)
cargo build --release --quiet
k=$PWD/target/release/kerrain
dir=out/campus-truth-$scale
mkdir -p "$dir"
[ -f "$dir/scene/truth.tif" ] || $k synth campus --scale "$scale" --out "$dir/scene" 2>/dev/null
read -r width depth < <(python3 -c "
import re; h = open('$dir/scene/points.xyz').readline()
m = re.search(r'over (\d+) x (\d+) m', h); print(m.group(1), m.group(2))")
echo "| stationary.seed | learned noise sd (m) | MSE | cover 2σ | by fifth of predicted sd | variance 0 | NoData | max / p99 overlap disagreement (m) | median sd (m) |"
echo "|---|---|---|---|---|---|---|---|---|"
for seed in "${seeds[@]}"; do
  printf '[stationary]\nseed = %s\n' "$seed" >"$dir/model-$seed.toml"
  keys=${TWO_SCALE:-}${COVERED:+${TWO_SCALE:+;}covered = $COVERED}
  [ -z "$keys" ] || printf '[two_scale]\n%s\n' "$(tr ';' '\n' <<<"$keys" | sed 's/^ *//')" >>"$dir/model-$seed.toml"
  cat >"$dir/job-$seed.toml" <<EOF
[input]
path = "scene/points.xyz"
[mls]
level_gap = 0.5
${OVERHANG_RADIUS:+overhang_radius = $OVERHANG_RADIUS}
[model]
preset = "model-$seed.toml"
[output]
dir = "map-$seed"
resolution = 0.1
crs = "EPSG:32632"
extent = [0.0, 0.0, $width.0, $depth.0]
EOF
  rm -rf "$dir/map-$seed"
  $k run "$dir/job-$seed.toml" 2>"$dir/log-$seed"
  python3 scripts/truth-calibration.py "$dir/map-$seed" "$dir/scene/truth.tif" --json "$dir/cal-$seed.json" >/dev/null
  python3 - "$dir" "$seed" <<'PY'
import json, re, sys
d, seed = sys.argv[1:]
c = json.load(open("%s/cal-%s.json" % (d, seed)))
r = json.load(open("%s/map-%s/report.json" % (d, seed)))
noise = re.search(r"noise sd ([0-9.]+) m", open("%s/log-%s" % (d, seed)).read()).group(1)
print("| %s | %s | %.4f | %.3f | %s | %.2g %% | %.2g %% | %.2f / %.2f | %.3f |" % (
    seed, noise, c["mse"], c["coverage_2sd"], " ".join("%.3f" % v for v in c["coverage_2sd_by_sd_fifth"]),
    100 * c["variance_zero_fraction"], 100 * c["nodata_fraction"], r["max_overlap_disagreement_m"],
    r["p99_overlap_disagreement_m"], sorted(c["median_sd_by_fifth"])[2]))
PY
done
