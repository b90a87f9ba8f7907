#!/usr/bin/env python3
"""GDAL reads kerrain's rasters as kerrain meant them.

    python3 tests/python/check_geotiff.py target/release/kerrain [pipelines/ci.toml]

Runs the job into a temporary directory, then with GDAL's own tools (gdal-bin):
`gdalinfo -json -stats` must give EPSG:32612, the geotransform of the grid in report.json,
Float32, 256 x 256 DEFLATE tiles, NoData -9999, elevations inside the input's z range and non-negative variances;
`gdal_translate -of XYZ` values sampled at the held-out points give the MSE report.json has.
"""
import json
import os
import subprocess
import sys
import tempfile

import numpy as np


def gdalinfo(path):
    out = subprocess.run(["gdalinfo", "-json", "-stats", path], capture_output=True, text=True, check=True)
    return json.loads(out.stdout)


def main():
    kerrain = sys.argv[1]
    job = sys.argv[2] if len(sys.argv) > 2 else "pipelines/ci.toml"
    failures = []
    with tempfile.TemporaryDirectory() as tmp:
        subprocess.run([kerrain, "run", job, "--out", tmp], check=True)
        report = json.load(open(os.path.join(tmp, "report.json")))
        g = report["grid"]
        xmin, ymin, xmax, ymax = g["extent"]
        want_gt = [xmin, g["resolution"], 0.0, ymax, 0.0, -g["resolution"]]
        z = np.loadtxt(report["input"], comments="#", ndmin=2)[:, 2]
        for name in ("elevation", "variance"):
            path = os.path.join(tmp, name + ".tif")
            info = gdalinfo(path)
            band = info["bands"][0]
            wkt = info["coordinateSystem"]["wkt"]
            checks = {
                "EPSG:32612": 'ID["EPSG",32612]' in wkt,
                "geotransform": np.allclose(info["geoTransform"], want_gt, rtol=0, atol=1e-6),
                "size": info["size"] == [g["cols"], g["rows"]],
                "Float32": band["type"] == "Float32",
                "NoData -9999": band.get("noDataValue") == -9999.0,
                "tiled 256x256": band["block"] == [256, 256],
                "DEFLATE": info["metadata"].get("IMAGE_STRUCTURE", {}).get("COMPRESSION") == "DEFLATE",
            }
            lo, hi = band["minimum"], band["maximum"]
            if name == "elevation":
                checks["z range"] = z.min() - 1.0 <= lo <= hi <= z.max() + 1.0
            else:
                checks["variance >= 0"] = lo >= 0.0 and hi < 10.0
            print("%s: %s, min %.4f max %.4f, %s" % (name, info["size"], lo, hi,
                                                   ", ".join("%s %s" % (k, "ok" if v else "FAIL") for k, v in checks.items())))
            failures += ["%s: %s" % (name, k) for k, v in checks.items() if not v]
        xyz = os.path.join(tmp, "elevation.xyz")
        subprocess.run(["gdal_translate", "-q", "-of", "XYZ", os.path.join(tmp, "elevation.tif"), xyz], check=True)
        cells = np.loadtxt(xyz)
        grid = cells[:, 2].reshape(g["rows"], g["cols"])
        test = np.loadtxt(report["test"]["file"], comments="#", ndmin=2)
        col = np.floor((test[:, 0] - xmin) / g["resolution"]).astype(int)
        row = np.floor((ymax - test[:, 1]) / g["resolution"]).astype(int)
        inside = (col >= 0) & (row >= 0) & (col < g["cols"]) & (row < g["rows"])
        vals = grid[row[inside], col[inside]]
        ok = vals != -9999.0
        mse = float(np.mean((vals[ok] - test[inside][ok, 2]) ** 2))
        print("held-out MSE through GDAL %.9g on %d points; report.json %.9g on %d"
              % (mse, ok.sum(), report["test"]["mse"], report["test"]["scored"]))
        if ok.sum() != report["test"]["scored"] or abs(mse - report["test"]["mse"]) > 1e-6 * max(mse, 1e-12):
            failures.append("held-out MSE through GDAL differs from report.json")
    if failures:
        print("\n".join(["FAIL"] + failures))
        sys.exit(1)
    print("OK: GDAL reads the rasters with the CRS, grid, NoData and values kerrain reports")


if __name__ == "__main__":
    main()
