#!/usr/bin/env bash
# The default model's MSE relative to TIN's at a split's occluded test points, by distance to
# the nearest training point in spacings (the gap blend's bins), from `kerrain predict`.
#   scripts/error-by-distance.sh SPLIT_DIR     (SPLIT_DIR/{train,test_occluded}.xyz)
# Needs numpy and scipy (scikit-learn's dependency, tests/python/requirements.txt).
set -euo pipefail
cd "$(dirname "$0")/.."
dir=$1
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
for method in adaptive tin; do
  target/release/kerrain predict --method $method --train "$dir/train.xyz" \
    --at "$dir/test_occluded.xyz" --out "$tmp/$method.txt" 2>/dev/null
done
python3 - "$dir" "$tmp" <<'PY'
import sys
import numpy as np
from scipy.spatial import cKDTree
split, tmp = sys.argv[1:]
train = np.loadtxt(split + "/train.xyz")
test = np.loadtxt(split + "/test_occluded.xyz")
tree = cKDTree(train[:, :2])
spacing = np.median(tree.query(train[:, :2], k=2)[0][:, 1])
d = tree.query(test[:, :2])[0] / spacing
err = {m: np.loadtxt("%s/%s.txt" % (tmp, m))[:, 2] - test[:, 2] for m in ("adaptive", "tin")}
print("| spacings from the data | points | TIN MSE | default / TIN |")
print("|---|---|---|---|")
edges = [0, 1.5, 3, 6, 12, 24, np.inf]
for lo, hi in zip(edges, edges[1:]):
    m = (d >= lo) & (d < hi)
    if m.any():
        tin = np.mean(err["tin"][m] ** 2)
        print("| %g-%g | %d | %.4g | %.2f |" % (lo, hi, m.sum(), tin, np.mean(err["adaptive"][m] ** 2) / tin))
PY
