#!/usr/bin/env python3
"""A COPC file written by an independent tool (copclib, PyPI) reads as the same points in
plain LAZ (laspy), and maps to the same rasters.

    python3 tests/python/check_copc.py target/release/kerrain

`kerrain synth campus --scale 0.02` gives 10,600 points; copclib writes them as COPC with a
three-level octree (`make_copc.write_copc`); laspy reads that file back and writes its points as
plain LAZ. Then:
- `kerrain info --json`: the same point count, bounds and classes; the COPC file's octree
  levels (nodes, points) are those copclib was given;
- `kerrain run` on both (10 cm cells): the same elevation and variance values (GDAL);
- `kerrain reduce --crop` of a quarter of the area: the same cells, the COPC reader handing
  out only the points inside (it decodes only the octree nodes meeting the crop:
  `copc::tests` in kerrain-io, on tests/data/seed-copc.copc.laz).
"""
import json
import os
import subprocess
import sys
import tempfile

import laspy
import numpy as np

from make_copc import write_copc


def pixels(path):
    raw = path + ".raw"
    subprocess.run(["gdal_translate", "-q", "-of", "ENVI", path, raw], check=True)
    data = open(raw, "rb").read()
    for f in (raw, raw + ".aux.xml", path + ".hdr", raw[:-4] + ".hdr"):
        if os.path.exists(f):
            os.remove(f)
    return data


def reduced(kerrain, path, crop, out):
    subprocess.run([kerrain, "reduce", path, "--crop", ",".join("%.3f" % v for v in crop), "--out", out],
                   check=True, stderr=subprocess.DEVNULL)
    lines = open(out).read().splitlines()
    head = [l for l in lines if l.startswith("#")]
    read = int(head[0].split(": ")[1].split(" points read")[0])
    return read, [l for l in lines if not l.startswith("#")]


def main():
    kerrain = os.path.abspath(sys.argv[1])
    failures = []
    with tempfile.TemporaryDirectory() as tmp:
        subprocess.run([kerrain, "synth", "campus", "--scale", "0.02", "--out", os.path.join(tmp, "campus")],
                       check=True, stderr=subprocess.DEVNULL)
        pts = np.loadtxt(os.path.join(tmp, "campus", "points.xyz"), comments="#")
        copc_path = os.path.join(tmp, "points.copc.laz")
        levels = write_copc(copc_path, pts)
        las = laspy.read(copc_path)
        header = laspy.LasHeader(point_format=6, version="1.4")
        header.offsets, header.scales = las.header.offsets, las.header.scales
        plain = laspy.LasData(header)
        for dim in ("X", "Y", "Z", "classification", "return_number", "number_of_returns"):
            setattr(plain, dim, las[dim])
        plain_path = os.path.join(tmp, "points.laz")
        plain.write(plain_path)

        def info(path):
            out = subprocess.run([kerrain, "info", path, "--json"], capture_output=True, text=True, check=True)
            return json.loads(out.stdout)

        a, b = info(copc_path), info(plain_path)
        octree = {l["level"]: (l["nodes"], l["points"]) for l in a["octree"] or []}
        checks = {
            "formats copc / laz": (a["format"], b["format"]) == ("copc", "laz"),
            "same points": a["points"] == b["points"] == len(pts),
            "same bounds": np.allclose(a["bounds"], b["bounds"], rtol=0, atol=1e-9),
            "same classes": a["classes"] == b["classes"],
            "octree levels as written": octree == levels,
        }
        print("kerrain info: %d points each, bounds %s; octree %s (copclib wrote %s)"
              % (a["points"], a["bounds"], octree, levels))

        rasters = {}
        for name, path in (("copc", copc_path), ("laz", plain_path)):
            job = os.path.join(tmp, name + ".toml")
            with open(job, "w") as f:
                f.write('[input]\npath = "%s"\n[output]\ndir = "%s"\nresolution = 0.1\ncrs = "EPSG:32632"\n[tiling]\ncore = 8.0\n'
                        % (os.path.basename(path), name + "-map"))
            subprocess.run([kerrain, "run", job], check=True, stderr=subprocess.DEVNULL)
            rasters[name] = [pixels(os.path.join(tmp, name + "-map", r + ".tif")) for r in ("elevation", "variance")]
        checks["same rasters"] = rasters["copc"] == rasters["laz"]
        print("kerrain run: elevation and variance values %s" % ("identical" if checks["same rasters"] else "DIFFER"))

        lo, hi = pts.min(0), pts.max(0)
        crop = [lo[0], lo[1], (lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2]
        read_copc, cells_copc = reduced(kerrain, copc_path, crop, os.path.join(tmp, "a.xyz"))
        read_laz, cells_laz = reduced(kerrain, plain_path, crop, os.path.join(tmp, "b.xyz"))
        checks["same cropped cells"] = cells_copc == cells_laz and len(cells_copc) > 0
        checks["COPC reads by area"] = read_copc < read_laz == len(pts)
        print("kerrain reduce --crop (a quarter): %d cells from COPC (%d points read: those inside), %d from LAZ (%d read)"
              % (len(cells_copc), read_copc, len(cells_laz), read_laz))
        print(", ".join("%s %s" % (k, "ok" if v else "FAIL") for k, v in checks.items()))
        failures += [k for k, v in checks.items() if not v]
    if failures:
        print("\n".join(["FAIL"] + failures))
        sys.exit(1)
    print("OK: COPC written by copclib gives the points, bounds and rasters of the same points in LAZ")


if __name__ == "__main__":
    main()
