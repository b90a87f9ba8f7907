#!/usr/bin/env python3
"""Calibration of a map's variance against a known truth raster (e.g. `kerrain synth campus`).

Usage: scripts/truth-calibration.py MAP_DIR TRUTH_TIF [--json OUT]
Reads MAP_DIR/elevation.tif and MAP_DIR/variance.tif (latent variance of the height) with
tifffile (and imagecodecs, which decodes the rasters' floating-point predictor), and prints: cells with a value, cells with variance exactly 0, MSE against the
truth, 2-sigma coverage of the truth overall and per fifth of the valued cells ordered by
predicted sd, and the fraction of truth cells left NoData.
"""
import json
import sys

import numpy as np
import tifffile


def read(path):
    with tifffile.TiffFile(path) as t:
        page = t.pages[0]
        data = page.asarray().astype(np.float64)
        nodata = page.tags.get(42113)
        if nodata is not None:
            data[data == float(str(nodata.value).strip("\x00"))] = np.nan
    return data


def main():
    args = sys.argv[1:]
    out_json = None
    if "--json" in args:
        k = args.index("--json")
        out_json = args[k + 1]
        del args[k : k + 2]
    map_dir, truth_path = args
    truth = read(truth_path)
    mean = read(map_dir + "/elevation.tif")
    var = read(map_dir + "/variance.tif")
    if truth.shape != mean.shape:
        sys.exit("grid mismatch: truth %s map %s" % (truth.shape, mean.shape))
    has_truth = np.isfinite(truth)
    valued = has_truth & np.isfinite(mean) & np.isfinite(var)
    err = (mean - truth)[valued]
    sd = np.sqrt(np.maximum(var[valued], 0.0))
    inside = np.abs(err) <= 2.0 * sd
    order = np.argsort(sd, kind="stable")
    fifths = np.array_split(order, 5)
    result = {
        "cells_truth": int(has_truth.sum()),
        "cells_valued": int(valued.sum()),
        "nodata_fraction": float(1.0 - valued.sum() / max(has_truth.sum(), 1)),
        "variance_zero_fraction": float(np.mean(var[valued] == 0.0)),
        "mse": float(np.mean(err**2)),
        "coverage_2sd": float(inside.mean()),
        "coverage_2sd_by_sd_fifth": [float(inside[f].mean()) for f in fifths],
        "median_sd_by_fifth": [float(np.median(sd[f])) for f in fifths],
        "rmse_by_sd_fifth": [float(np.sqrt(np.mean(err[f] ** 2))) for f in fifths],
    }
    print(json.dumps(result, indent=1))
    if out_json:
        with open(out_json, "w") as f:
            json.dump(result, f, indent=1)


if __name__ == "__main__":
    main()
