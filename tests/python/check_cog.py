#!/usr/bin/python3
"""GDAL's Cloud-Optimized GeoTIFF validator accepts kerrain's rasters, and GDAL reads their
overviews and band metadata as kerrain means them.

    /usr/bin/python3 tests/python/check_cog.py target/release/kerrain [pipelines/ci.toml]

Runs with Debian's python3 (python3-gdal: the `osgeo` bindings and the validator
`osgeo_utils.samples.validate_cloud_optimized_geotiff`). Maps the job's rasters, and a map of
at least 1500 x 700 cells (`kerrain synth campus --scale 0.1`, 6 cm cells, `output.std = true`, NoData
beyond 0.4 m from the points),
then checks on each raster:
- the validator (with its full check of the tiles' size and trailer bytes) reports no error;
- `gdalinfo -json`: the band's description and unit (elevation m, variance m2, standard
  deviation m); on the large map, overviews down to one 256 x 256 block, each halving the one
  before (rounding up);
- the first overview's cells are the mean of the valid cells under them (numpy on the raster
  read by GDAL), NoData where none is valid;
- std.tif is the square root of variance.tif;
- `gdal_translate -of COG -co COMPRESS=DEFLATE -co PREDICTOR=YES` of our file is within 20 %
  of our size (also printed: GDAL's default COG, LZW without predictor);
and that `output.format = "gtiff"` writes the same values without overviews.
"""
import json
import os
import subprocess
import sys
import tempfile

import numpy as np
from osgeo import gdal
from osgeo_utils.samples import validate_cloud_optimized_geotiff as cog

gdal.UseExceptions()
UNITS = {"elevation": "m", "variance": "m2", "std": "m"}
DESCRIPTIONS = {"elevation": "elevation", "variance": "variance", "std": "standard deviation"}


def read(path, overview=None):
    ds = gdal.Open(path)  # held while its band is read: GDAL frees bands with their dataset
    band = ds.GetRasterBand(1)
    if overview is not None:
        band = band.GetOverview(overview)
    return band.ReadAsArray().astype(np.float64)


def block_mean(a, nodata):
    """Mean of the valid cells of each 2 x 2 block (edges: the cells that exist)."""
    rows, cols = (a.shape[0] + 1) // 2, (a.shape[1] + 1) // 2
    valid = a != nodata
    s = np.zeros((rows, cols))
    n = np.zeros((rows, cols))
    for dr in (0, 1):
        for dc in (0, 1):
            part = a[dr::2, dc::2]
            ok = valid[dr::2, dc::2]
            s[: part.shape[0], : part.shape[1]] += np.where(ok, part, 0.0)
            n[: part.shape[0], : part.shape[1]] += ok
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(n > 0, s / np.maximum(n, 1), nodata), n > 0


def check_raster(path, name, big, failures):
    warnings, errors, _ = cog.validate(path, full_check=True)
    info = json.loads(subprocess.run(["gdalinfo", "-json", path], capture_output=True, text=True, check=True).stdout)
    band = info["bands"][0]
    overviews = [o["size"] for o in band.get("overviews", [])]
    checks = {
        "COG validator": not errors,
        "description": band.get("description") == DESCRIPTIONS[name],
        "unit": band.get("unit") == UNITS[name],
        "LAYOUT=COG": info["metadata"].get("IMAGE_STRUCTURE", {}).get("LAYOUT") == "COG",
    }
    if big:
        sizes = [info["size"]] + overviews
        halves = all(b == [(a[0] + 1) // 2, (a[1] + 1) // 2] for a, b in zip(sizes, sizes[1:]))
        checks["overviews down to one block"] = (
            len(overviews) > 0 and halves and max(sizes[-1]) <= 256 and max(sizes[-2]) > 256
        )
        nodata = band["noDataValue"]
        want, valid = block_mean(read(path), nodata)
        got = read(path, 0)
        close = np.allclose(got[valid], want[valid], rtol=2e-7, atol=1e-6) and np.all(got[~valid] == nodata)
        checks["overview 0 = mean of valid cells"] = close
        ours = os.path.getsize(path)
        tmp = path + ".gdal.tif"
        subprocess.run(["gdal_translate", "-q", "-of", "COG", "-co", "COMPRESS=DEFLATE", "-co", "PREDICTOR=YES", path, tmp], check=True)
        theirs = os.path.getsize(tmp)
        subprocess.run(["gdal_translate", "-q", "-of", "COG", path, tmp], check=True)
        default = os.path.getsize(tmp)
        os.remove(tmp)
        checks["within 20 % of gdal_translate -of COG"] = abs(ours - theirs) <= 0.2 * theirs
        print("%s: %d bytes; gdal_translate -of COG DEFLATE + predictor %d bytes (ours %+.1f %%), default COG (LZW) %d bytes"
              % (name, ours, theirs, 100.0 * (ours - theirs) / theirs, default))
    print("%s %s: overviews %s; %s" % (path, info["size"], overviews,
                                       ", ".join("%s %s" % (k, "ok" if v else "FAIL") for k, v in checks.items())))
    for e in errors:
        print("  validator: " + e)
    failures += ["%s: %s" % (path, k) for k, v in checks.items() if not v]


def run(kerrain, job, out):
    subprocess.run([kerrain, "run", job, "--out", out], check=True, stderr=subprocess.DEVNULL)


def main():
    kerrain = os.path.abspath(sys.argv[1])
    job = sys.argv[2] if len(sys.argv) > 2 else "pipelines/ci.toml"
    failures = []
    with tempfile.TemporaryDirectory() as tmp:
        small = os.path.join(tmp, "small")
        run(kerrain, job, small)
        for name in ("elevation", "variance"):
            check_raster(os.path.join(small, name + ".tif"), name, False, failures)
        # The same job as plain tiled GeoTIFF: the same values, no overviews.
        text = open(job).read().replace("[output]\n", '[output]\nformat = "gtiff"\n', 1)
        plain_job = os.path.join(os.path.dirname(os.path.abspath(job)), ".check-cog-gtiff.toml")
        with open(plain_job, "w") as f:
            f.write(text)
        try:
            run(kerrain, plain_job, os.path.join(tmp, "plain"))
        finally:
            os.remove(plain_job)
        for name in ("elevation", "variance"):
            a, b = os.path.join(small, name + ".tif"), os.path.join(tmp, "plain", name + ".tif")
            same = np.array_equal(read(a), read(b))
            ds = gdal.Open(b)
            flat = ds.GetRasterBand(1).GetOverviewCount() == 0
            print("gtiff %s: same values as cog %s, no overviews %s" % (name, "ok" if same else "FAIL", "ok" if flat else "FAIL"))
            if not (same and flat):
                failures.append("gtiff " + name)

        campus = os.path.join(tmp, "campus")
        subprocess.run([kerrain, "synth", "campus", "--scale", "0.1", "--out", campus], check=True, stderr=subprocess.DEVNULL)
        big_job = os.path.join(tmp, "big.toml")
        with open(big_job, "w") as f:
            f.write('[input]\npath = "campus/points.xyz"\n[mls]\nlevel_gap = 0.5\n'
                    '[output]\ndir = "big"\nresolution = 0.06\ncrs = "EPSG:32632"\nstd = true\nmax_gap = 0.4\n'
                    '[tiling]\ncore = 8.0\n')
        big = os.path.join(tmp, "big")
        run(kerrain, big_job, big)
        report = json.load(open(os.path.join(big, "report.json")))
        size = report["grid"]
        print("large map: %d x %d cells, %d NoData" % (size["cols"], size["rows"], report["cells_nodata"]))
        if size["cols"] < 1500 or size["rows"] < 700:
            failures.append("large map is only %d x %d" % (size["cols"], size["rows"]))
        for name in ("elevation", "variance", "std"):
            check_raster(os.path.join(big, name + ".tif"), name, True, failures)
        var, sd = read(os.path.join(big, "variance.tif")), read(os.path.join(big, "std.tif"))
        ok = var != -9999.0
        root = np.array_equal(ok, sd != -9999.0) and np.allclose(sd[ok], np.sqrt(var[ok]), rtol=1e-6, atol=0)
        print("std.tif = sqrt(variance.tif): %s" % ("ok" if root else "FAIL"))
        if not root:
            failures.append("std.tif is not the square root of variance.tif")
    if failures:
        print("\n".join(["FAIL"] + failures))
        sys.exit(1)
    print("OK: GDAL's COG validator accepts every raster; overviews, band descriptions and units as meant")


if __name__ == "__main__":
    main()
