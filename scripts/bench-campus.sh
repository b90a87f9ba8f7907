#!/usr/bin/env bash
# Campus-scale benchmark: `kerrain synth campus --scale S` (S = 1: 530,000 points over
# 300 x 150 m), then in the same run `kerrain run` (10 cm, default model, variance) and
# `gdal_grid -a linear` on the same reduced points and grid. Prints wall time, CPU time and
# peak RSS of both, kerrain's per-stage seconds (report.json), the time ratio and both MSEs
# against the scene's truth raster. Usage: scripts/bench-campus.sh [SCALE] [METHOD] [CORE] [PAIRS]
# (CORE: the tile core in metres, or `default` for the job's default, which is the default;
# PAIRS: kerrain and gdal_grid run in turn this many times, default 3, the median pair
# by wall-time ratio printed with the spread).
# Needs gdal-bin (gdal_grid) and python3 with numpy.
set -euo pipefail
cd "$(dirname "$0")/.."
scale=${1:-1}
method=${2:-adaptive}
core=${3:-default}
pairs=${4:-3}
cargo build --release --quiet
k=target/release/kerrain
dir=out/bench-campus-$scale
mkdir -p "$dir"
$k synth campus --scale "$scale" --out "$dir/scene" 2>/dev/null
read -r width depth < <(python3 -c "
import re; h = open('$dir/scene/points.xyz').readline()
m = re.search(r'over (\d+) x (\d+) m', h); print(m.group(1), m.group(2))")
cat >"$dir/job.toml" <<EOF
[input]
path = "scene/points.xyz"
[mls]
level_gap = 0.5
[output]
dir = "map"
resolution = 0.1
crs = "EPSG:32632"
extent = [0.0, 0.0, $width.0, $depth.0]
[model]
method = "$method"
EOF
[ "$core" = default ] || printf '[tiling]\ncore = %s\n' "$core" >>"$dir/job.toml"
# gdal_grid on the points kerrain mapped (after the same multi-level surface reduction).
$k reduce "$dir/scene/points.xyz" --level-gap 0.5 --out "$dir/reduced.xyz" 2>/dev/null
{ echo "x,y,z"; grep -v '^#' "$dir/reduced.xyz" | tr ' ' ','; } >"$dir/reduced.csv"
cat >"$dir/reduced.vrt" <<EOF
<OGRVRTDataSource><OGRVRTLayer name="reduced"><SrcDataSource>$PWD/$dir/reduced.csv</SrcDataSource>
<GeometryType>wkbPoint</GeometryType><GeometryField encoding="PointFromColumns" x="x" y="y" z="z"/>
</OGRVRTLayer></OGRVRTDataSource>
EOF
cols=$((width * 10)); rows=$((depth * 10))
rm -f "$dir"/time-kerrain-* "$dir"/time-gdal-*
for p in $(seq 1 "$pairs"); do
  rm -rf "$dir/map"
  /usr/bin/time -f "%e %U %S %M" -o "$dir/time-kerrain-$p" $k run "$dir/job.toml" 2>"$dir/kerrain.log"
  rm -f "$dir/gdal_linear.tif"
  /usr/bin/time -f "%e %U %S %M" -o "$dir/time-gdal-$p" gdal_grid -q -a linear -ot Float32 \
    -txe 0 "$width" -tye 0 "$depth" -outsize "$cols" "$rows" -a_srs EPSG:32632 \
    -zfield z -l reduced "$dir/reduced.vrt" "$dir/gdal_linear.tif"
done
python3 - "$dir" "$pairs" <<'PY'
import json, subprocess, sys
import numpy as np
d = sys.argv[1]
def read(path):
    asc = path + ".asc"
    subprocess.run(["gdal_translate", "-q", "-of", "AAIGrid", path, asc], check=True)
    lines = open(asc).read().splitlines()
    n = sum(1 for l in lines[:7] if l[:1].isalpha())
    head = {l.split()[0].lower(): l.split()[1] for l in lines[:n]}
    rows = int(head["nrows"])
    data = np.array([[float(v) for v in l.split()] for l in lines[n:n + rows]])
    data[data == float(head.get("nodata_value", "nan"))] = np.nan
    return data
truth = read(d + "/scene/truth.tif")
ours = read(d + "/map/elevation.tif")
gdal = read(d + "/gdal_linear.tif")
if gdal.shape != truth.shape:
    sys.exit("grid mismatch: gdal %s truth %s" % (gdal.shape, truth.shape))
both = np.isfinite(truth) & np.isfinite(ours) & np.isfinite(gdal)
mse = lambda a: float(np.mean((a[both] - truth[both]) ** 2))
def times(name, p):
    wall, user, sysc, rss = open("%s/time-%s-%d" % (d, name, p)).read().split()
    return float(wall), float(user) + float(sysc), int(rss) / 1024
pairs = int(sys.argv[2])
runs = [(times("kerrain", p), times("gdal", p)) for p in range(1, pairs + 1)]
r = json.load(open(d + "/map/report.json"))
print("points %d read, %d after reduction; grid %d x %d; %d tiles" % (
    r["points_read"], r["points_reduced"], r["grid"]["cols"], r["grid"]["rows"], r["tiles"]))
for p, (ours_t, gdal_t) in enumerate(runs, 1):
    for name, (wall, cpu, rss) in (("kerrain", ours_t), ("gdal", gdal_t)):
        print("pair %d  %-8s wall %7.1f s  cpu %7.1f s  peak RSS %6.0f MB" % (p, name, wall, cpu, rss))
ratio = sorted((o[0] / g[0], o[1] / g[1], p) for p, (o, g) in enumerate(runs, 1))
wall_r, cpu_r, p = ratio[len(ratio) // 2]
print("kerrain stages (s, last run): " + ", ".join("%s %.1f" % kv for kv in r["seconds"].items()))
print("median pair (%d of %d) kerrain / gdal_grid linear: wall %.2fx, cpu %.2fx (wall ratios %s)" % (
    p, pairs, wall_r, cpu_r, ", ".join("%.2f" % w for w, _, _ in ratio)))
print("MSE vs truth on %d cells both valued: kerrain %.5f, gdal_grid linear %.5f" % (both.sum(), mse(ours), mse(gdal)))
PY
