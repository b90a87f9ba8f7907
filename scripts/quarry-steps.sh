#!/usr/bin/env bash
# The default model at cliffs: `kerrain synth quarry` (benches between near-vertical faces
# 10-50 m high) with seeds 0-5, each split by scripts/make-split.py (shadow wedges,
# rectangles, 20 % at random, as the real splits) and scored by `kerrain eval` against TIN,
# IDW and the stationary GP; then, at the test points on the benches, the default model's
# and TIN's squared error by horizontal distance to the nearest face (`kerrain predict`),
# where a smooth trend across a face would show: their ratio (the two MSEs in m², test
# heights with their noise of 0.05 m). Prints a Markdown table.
#   scripts/quarry-steps.sh [SEED ...]
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet
K=target/release/kerrain
seeds=("$@")
[ ${#seeds[@]} -gt 0 ] || seeds=(0 1 2 3 4 5)
for seed in "${seeds[@]}"; do
  dir=out/quarry/$seed
  # The scene and its split are kept; the model's figures are always recomputed.
  if [ ! -f "$dir/split/test.xyz" ]; then
    $K synth quarry --seed "$seed" --out "$dir" 2>/dev/null
    python3 scripts/make-split.py "$dir/points.xyz" "$dir/split" >/dev/null
  fi
  $K eval --train "$dir/split/train.xyz" --test "$dir/split/test.xyz" \
    --methods adaptive,tin,idw,standard --out "$dir/eval" >/dev/null 2>&1
  for m in adaptive tin; do
    $K predict --method "$m" --train "$dir/split/train.xyz" --at "$dir/split/test.xyz" \
      --out "$dir/$m.pred" 2>/dev/null
  done
done
python3 - "${seeds[@]}" <<'PY'
import json, math, sys
import numpy as np
bands = [(0, 1), (1, 5), (5, 20), (20, math.inf)]
print("| seed | faces (m) | ratio all | ratio occluded | cover 2σ | "
      + " | ".join("%g-%g m from a face" % b for b in bands) + " |")
print("|---|---|---|---|---|" + "---|" * len(bands))
logs = [[], []]
for seed in sys.argv[1:]:
    d = "out/quarry/%s" % seed
    scene = json.load(open(d + "/scene.json"))
    rows = {r["method"]: r for r in json.load(open(d + "/eval.json"))["methods"]}
    base = [min(rows[m][k] for m in ("tin", "idw", "standard")) for k in ("mse", "mse_occluded")]
    ratio = [rows["adaptive"][k] / b for k, b in zip(("mse", "mse_occluded"), base)]
    for log, r in zip(logs, ratio):
        log.append(math.log(r))
    test = np.loadtxt(d + "/split/test.xyz", ndmin=2)
    err = {m: np.loadtxt(d + "/%s.pred" % m, ndmin=2)[:, 2] - test[:, 2] for m in ("adaptive", "tin")}
    r = np.hypot(test[:, 0] - scene["centre"][0], test[:, 1] - scene["centre"][1])
    face = np.min([np.abs(r - f["radius"]) for f in scene["faces"]], axis=0)
    cells = []
    for lo, hi in bands:
        m = (face >= lo) & (face < hi)
        a, t = np.mean(err["adaptive"][m] ** 2), np.mean(err["tin"][m] ** 2)
        cells.append("%.3f (%.3g / %.3g)" % (a / t, a, t))
    heights = ", ".join("%.0f" % f["height"] for f in scene["faces"])
    print("| %s | %s | %.3f | %.3f | %.3f | %s |" % (
        seed, heights, ratio[0], ratio[1], rows["adaptive"]["cover2"], " | ".join(cells)))
means = tuple(math.exp(sum(l) / len(l)) for l in logs)
print("| geometric mean | | **%.3f** | **%.3f** | |" % means + " |" * len(bands))
PY
