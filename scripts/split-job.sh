#!/usr/bin/env bash
# The map job on a real split: `kerrain run` on the split's train.xyz at resolution RES
# (default tiles) with `[check] test = <split>/test.xyz`, and the figures of its report.json:
# the check's MSE and 95 % interval coverage against the held-out points, and the tiles'
# disagreement before blending at every overlap cell and where both tiles had data within
# the support radius (max / p99). Prints one Markdown table row.
# Usage: scripts/split-job.sh NAME SPLIT_DIR RES   (e.g. lone-star ../shared/data/gh/lone_star_tls/split 0.1)
set -euo pipefail
cd "$(dirname "$0")/.."
name=$1 split=$(realpath "$2") res=$3
cargo build --release --quiet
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
target/release/kerrain run "$dir/job.toml" 2>"$dir/log"
python3 - "$dir/map/report.json" "$name" "$res" <<'PY'
import json, sys
r = json.load(open(sys.argv[1]))
c = r["check"]
print("| %s | %s m | %.4f | %.3f | %.3f / %.3f m | %.3f / %.3f m |" % (
    sys.argv[2], sys.argv[3], c["rmse"] ** 2, c["coverage"]["0.95"],
    r["max_overlap_disagreement_m"], r["p99_overlap_disagreement_m"],
    r["max_overlap_disagreement_near_data_m"], r["p99_overlap_disagreement_near_data_m"]))
PY
