#!/usr/bin/env python3
"""Where the variance fails to cover the truth, per fifth of cells by predicted sd.

Usage: scripts/failing-cells.py MAP_DIR TRUTH_TIF
Reads MAP_DIR/elevation.tif and variance.tif and the truth raster (tifffile); for each fifth
of the valued cells ordered by predicted sd prints the fraction of cells whose error exceeds
2 sd, the share of those with the map above the truth, their median |error| and the share
lying on flat truth (relief below 0.1 m over the 3 x 3 cells around them).
"""
import sys

import numpy as np
import tifffile
from scipy.ndimage import maximum_filter, minimum_filter

map_dir, truth_path = sys.argv[1:3]
truth = tifffile.imread(truth_path).astype(float)
mean = tifffile.imread(map_dir + "/elevation.tif").astype(float)
var = tifffile.imread(map_dir + "/variance.tif").astype(float)
ok = (truth > -9000) & (mean > -9000) & np.isfinite(truth)
sd = np.sqrt(np.where(ok, var, 0.0))
err = np.where(ok, mean - truth, 0.0)
t = np.where(ok, truth, np.nan)
relief = maximum_filter(np.nan_to_num(t, nan=-1e9), 3) - minimum_filter(np.nan_to_num(t, nan=1e9), 3)
edges = np.quantile(sd[ok], [0.2, 0.4, 0.6, 0.8])
bounds = [0.0] + list(edges) + [np.inf]
print("fifth | cells | failing | map above truth | median |error| (m) | on flat truth")
for i in range(5):
    fifth = ok & (sd > bounds[i]) & (sd <= bounds[i + 1]) if i else ok & (sd <= bounds[1])
    fail = fifth & (np.abs(err) > 2 * sd)
    n = max(fail.sum(), 1)
    print("%d | %d | %.3f | %.3f | %.3f | %.3f" % (
        i, fifth.sum(), fail.sum() / max(fifth.sum(), 1), (err[fail] > 0).sum() / n,
        np.median(np.abs(err[fail])) if fail.any() else 0.0, (relief[fail] < 0.1).sum() / n))
