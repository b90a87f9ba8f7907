#!/usr/bin/env bash
# The bundled example: the map job pipelines/example.toml (out/example-job/), then the paper's
# artificial terrain with noise 0.3 and 15 % of the
# cells removed, predicted by the default model, Bounded Linear, the stationary GP and TIN,
# scored against the noise-free truth. Output in out/example/.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet
k=target/release/kerrain
# The map job: real lidar crop -> elevation.tif, variance.tif, report.json, report.html.
$k run pipelines/example.toml
python3 -c "import json; r = json.load(open('out/example-job/report.json')); c = r['check']; print('job: %d cells, %d tiles, held-out RMSE %.3g m, LE90 %.3g m, 95 %% coverage %.3f on %d points, %.1f s' % (r['cells_with_value'], r['tiles'], c['rmse'], c['le90'], c['coverage']['0.95'], c['scored'], r['seconds']['total']))"
dir=out/example
$k synth paper --noise 0.3 --removed 0.15 --seed 1 --out "$dir"
for m in adaptive standard bounded-linear tin; do
  $k predict --train "$dir/train.xyz" --at "$dir/grid.xyz" --out "$dir/$m.txt" \
    --method "$m" --config configs/paper-synthetic.toml
  # grid.xyz holds the truth in column 3; the prediction's mean is column 3 too.
  paste <(grep -v '^#' "$dir/grid.xyz") <(grep -v '^#' "$dir/$m.txt") |
    awk -v m="$m" '{ e = $6 - $3; s += e * e; n++ } END { printf "%-15s MSE against truth at all %d cells: %.4f\n", m, n, s / n }'
done
echo "predictions (x y mean variance) in $dir/"
