#!/usr/bin/env bash
# Regenerates tests/data/ fixtures from ../shared/data (not needed by CI: the outputs are committed).
set -euo pipefail
cd "$(dirname "$0")/.."
python3 - <<'PY'
import numpy as np
src = '../shared/data/gh/lone_star_tls/split/train.xyz'
a = np.loadtxt(src, comments='#')
x0, y0 = 515378.6, 4918348.4
m = (a[:, 0] >= x0) & (a[:, 0] < x0 + 4) & (a[:, 1] >= y0) & (a[:, 1] < y0 + 4)
c = a[m]
with open('tests/data/lone_star_crop.xyz', 'w') as f:
    f.write("# lone_star_crop: a 4 m x 4 m crop of ../shared/data/gh/lone_star_tls/split/train.xyz\n")
    f.write("# crop: %.1f <= x < %.1f, %.1f <= y < %.1f (file order kept)\n" % (x0, x0 + 4, y0, y0 + 4))
    f.write("# source: github.com/PDAL/PDAL test/data/ept/source/lone-star.laz @ ccf0ab7046072f68cab78734e90d0d3149f3af10, lowest point per 10 cm cell; BSD (PDAL)\n")
    f.write("# crs: EPSG:32612 (inferred, see tests/data/README.md); units: metres\n")
    f.write("# n_points: %d\n# columns: x y z\n" % len(c))
    for p in c:
        f.write("%.3f %.3f %.3f\n" % tuple(p))
t = np.loadtxt('../shared/data/gh/lone_star_tls/split/test.xyz', comments='#')
m = (t[:, 0] >= x0) & (t[:, 0] < x0 + 4) & (t[:, 1] >= y0) & (t[:, 1] < y0 + 4)
with open('tests/data/lone_star_crop_test.xyz', 'w') as f:
    f.write("# lone_star_crop_test: the held-out points of the same crop, from ../shared/data/gh/lone_star_tls/split/test.xyz\n")
    f.write("# n_points: %d\n# columns: x y z\n" % m.sum())
    for p in t[m]:
        f.write("%.3f %.3f %.3f\n" % tuple(p))
PY
