#!/usr/bin/env bash
# The map job on a real split: `kerrain run` on the split's train.xyz at resolution RES
# (default tiles) with `[check] test = <split>/test.xyz`, and the figures of its report.json:
# the check's MSE and 95 % interval coverage against the held-out points, and the tiles'
# disagreement before blending at every overlap cell and where both tiles had data within
# the support radius (max / p99). Beside them, on the test points the job scored (those in
# a raster cell with a value), `kerrain predict`'s MSE at the points themselves and at the
# centres of their raster cells: a raster gives one height per cell, so the second is what
# the job can match. Prints one Markdown table row; needs tifffile and imagecodecs.
# Usage: scripts/split-job.sh NAME SPLIT_DIR RES   (e.g. lone-star ../shared/data/gh/lone_star_tls/split 0.1)
set -euo pipefail
cd "$(dirname "$0")/.."
name=$1 split=$(realpath "$2") res=$3
cargo build --release --quiet
k=target/release/kerrain
dir=out/split-job/$name
mkdir -p "$dir"
cat >"$dir/job.toml" <<TOML
[input]
path = "$split/train.xyz"
[output]
dir = "map"
resolution = $res
crs = "EPSG:32612"
[check]
test = "$split/test.xyz"
TOML
rm -rf "$dir/map"
$k run "$dir/job.toml" 2>"$dir/log"
# The job's value at each test point (its cell's), and the centre of that cell.
python3 - "$dir" "$split/test.xyz" <<'PY'
import sys
import numpy as np
import tifffile
d, test = sys.argv[1:3]
with tifffile.TiffFile(d + "/map/elevation.tif") as t:
    page = t.pages[0]
    z = page.asarray().astype(np.float64)
    tie, scale = page.tags[33922].value, page.tags[33550].value
x0, y0, r = tie[3], tie[4], scale[0]
te = np.loadtxt(test, ndmin=2)
col = np.floor((te[:, 0] - x0) / r).astype(int)
row = np.floor((y0 - te[:, 1]) / r).astype(int)
inside = (col >= 0) & (col < z.shape[1]) & (row >= 0) & (row < z.shape[0])
job = np.full(len(te), np.nan)
job[inside] = z[row[inside], col[inside]]
job[job < -9000] = np.nan
np.save(d + "/job-at-test.npy", job)
np.savetxt(d + "/centres.xy", np.c_[x0 + (col + 0.5) * r, y0 - (row + 0.5) * r], fmt="%.6f")
PY
$k predict --train "$split/train.xyz" --at "$split/test.xyz" --out "$dir/predict.pred" 2>/dev/null
$k predict --train "$split/train.xyz" --at "$dir/centres.xy" --out "$dir/centres.pred" 2>/dev/null
python3 - "$dir" "$split/test.xyz" "$name" "$res" <<'PY'
import json, sys
import numpy as np
d, test, name, res = sys.argv[1:5]
r = json.load(open(d + "/map/report.json"))
c = r["check"]
te = np.loadtxt(test, ndmin=2)
job = np.load(d + "/job-at-test.npy")
m = np.isfinite(job)
mse = lambda p: np.mean((p[m] - te[m, 2]) ** 2)
print("| %s | %s m | %.4f | %.3f | %.4f | %.4f | %.3f / %.3f m | %.3f / %.3f m |" % (
    name, res, c["rmse"] ** 2, c["coverage"]["0.95"],
    mse(np.loadtxt(d + "/predict.pred", ndmin=2)[:, 2]),
    mse(np.loadtxt(d + "/centres.pred", ndmin=2)[:, 2]),
    r["max_overlap_disagreement_m"], r["p99_overlap_disagreement_m"],
    r["max_overlap_disagreement_near_data_m"], r["p99_overlap_disagreement_near_data_m"]))
PY
