#!/usr/bin/env python3
"""GDAL reads kerrain's rasters as kerrain meant them.

    python3 tests/python/check_geotiff.py target/release/kerrain [pipelines/ci.toml]

Runs the job into a temporary directory, then with GDAL's own tools (gdal-bin):
`gdalinfo -json -stats` must give EPSG:32612, the geotransform of the grid in report.json,
Float32, 256 x 256 DEFLATE tiles, NoData -9999, elevations inside the input's z range and non-negative variances;
`gdal_translate -of XYZ` values sampled at the held-out points give, within 1 %, report.json's
`check` figures (rmse, mae, bias, le90, le95, max_abs, coverage of the 68 and 95 % intervals
of a new measurement with the model's `noise_variance`, rmsse, crps: numpy and math.erf).
"""
import json
import math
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
        def cells(name):
            xyz = os.path.join(tmp, name + ".xyz")
            subprocess.run(["gdal_translate", "-q", "-of", "XYZ", os.path.join(tmp, name + ".tif"), xyz], check=True)
            return np.loadtxt(xyz)[:, 2].reshape(g["rows"], g["cols"])
        elevation, variance = cells("elevation"), cells("variance")
        check = report["check"]
        test = np.loadtxt(check["file"], comments="#", ndmin=2)
        col = np.floor((test[:, 0] - xmin) / g["resolution"]).astype(int)
        row = np.floor((ymax - test[:, 1]) / g["resolution"]).astype(int)
        inside = (col >= 0) & (row >= 0) & (col < g["cols"]) & (row < g["rows"])
        vals = elevation[row[inside], col[inside]]
        ok = vals != -9999.0
        err = vals[ok] - test[inside][ok, 2]
        # A held-out point is a new measurement: the map's variance plus the model's noise.
        var = variance[row[inside], col[inside]][ok] + report["model"]["noise_variance"]
        sd = np.sqrt(var)
        z = err / sd
        cdf = 0.5 * (1.0 + np.vectorize(math.erf)(z / math.sqrt(2.0)))
        pdf = np.exp(-0.5 * z * z) / math.sqrt(2.0 * math.pi)
        ours = {
            "rmse": float(np.sqrt(np.mean(err ** 2))),
            "mae": float(np.mean(np.abs(err))),
            "bias": float(np.mean(err)),
            "le90": float(np.percentile(np.abs(err), 90)),
            "le95": float(np.percentile(np.abs(err), 95)),
            "max_abs": float(np.max(np.abs(err))),
            "coverage 0.95": float(np.mean(np.abs(err) <= 1.959963984540054 * sd)),
            "coverage 0.68": float(np.mean(np.abs(err) <= 0.994457883209753 * sd)),
            "rmsse": float(np.sqrt(np.mean(z ** 2))),
            "crps": float(np.mean(sd * (z * (2.0 * cdf - 1.0) + 2.0 * pdf - 1.0 / math.sqrt(math.pi)))),
        }
        theirs = dict(check)
        theirs["coverage 0.95"] = check["coverage"]["0.95"]
        theirs["coverage 0.68"] = check["coverage"]["0.68"]
        print("held-out points through GDAL: %d scored, report.json %d" % (ok.sum(), check["scored"]))
        if ok.sum() != check["scored"]:
            failures.append("scored points differ")
        if sum(b["scored"] for b in check["by_distance"]) != check["scored"]:
            failures.append("the distance bands do not add up to the scored points")
        for k, v in ours.items():
            close = abs(v - theirs[k]) <= 0.01 * abs(v)
            print("  %-14s GDAL + numpy %.6g, report.json %.6g %s" % (k, v, theirs[k], "ok" if close else "FAIL"))
            if not close:
                failures.append("%s differs from report.json by more than 1 %%" % k)
    if failures:
        print("\n".join(["FAIL"] + failures))
        sys.exit(1)
    print("OK: GDAL reads the rasters with the CRS, grid, NoData and values kerrain reports")


if __name__ == "__main__":
    main()
