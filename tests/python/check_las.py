#!/usr/bin/env python3
"""kerrain reads LAS and LAZ files written by an independent writer (laspy + lazrs) with
exactly the points laspy wrote, and rejects truncated or empty ones with a one-line error.

    python3 tests/python/check_las.py target/release/kerrain

For every point format 0-10 (LAS 1.2 for 0-3, 1.3 for 4-5, 1.4 for 6-10), as .las and as .laz:
`kerrain info --json` must report laspy's point count and bounds (to the file's scale),
and `kerrain reduce --cell 1` must keep one point per occupied 1 m cell, the lowest, with
the coordinates numpy computes from laspy's points (to the file's precision).
"""
import json
import os
import subprocess
import sys
import tempfile

import laspy
import numpy as np


def run(kerrain, *args):
    return subprocess.run([kerrain, *args], capture_output=True, text=True)


def write(path, fmt, n, seed):
    rng = np.random.default_rng(seed)
    version = "1.2" if fmt <= 3 else "1.3" if fmt <= 5 else "1.4"
    header = laspy.LasHeader(point_format=fmt, version=version)
    header.scales = [0.001, 0.001, 0.001]
    header.offsets = [500000.0, 4000000.0, 100.0]
    las = laspy.LasData(header)
    las.x = 500000.0 + rng.uniform(0, 50, n)
    las.y = 4000000.0 + rng.uniform(0, 30, n)
    las.z = 100.0 + rng.normal(0, 2, n)
    las.classification = rng.choice([1, 2, 7], n).astype(np.uint8)
    las.write(path)
    back = laspy.read(path)
    return np.column_stack([back.x, back.y, back.z]), np.asarray(back.classification)


def lowest_per_cell(xyz, cell):
    ix = np.floor(xyz[:, 0] / cell).astype(np.int64)
    iy = np.floor(xyz[:, 1] / cell).astype(np.int64)
    order = np.lexsort((xyz[:, 2], iy, ix))
    key = np.column_stack([ix, iy])[order]
    first = np.ones(len(order), bool)
    first[1:] = np.any(key[1:] != key[:-1], axis=1)
    return xyz[order[first]]


def main():
    kerrain = sys.argv[1]
    failures = []
    with tempfile.TemporaryDirectory() as tmp:
        for fmt in range(11):
            for ext in ("las", "laz"):
                path = os.path.join(tmp, "pf%d.%s" % (fmt, ext))
                xyz, cls = write(path, fmt, 2000 + 37 * fmt, fmt)
                out = run(kerrain, "info", "--json", path)
                if out.returncode != 0:
                    failures.append("%s: info failed: %s" % (path, out.stderr.strip()))
                    continue
                got = json.loads(out.stdout)
                want = np.r_[xyz.min(0), xyz.max(0)]
                if got["points"] != len(xyz) or np.max(np.abs(np.array(got["bounds"]) - want)) > 5e-4:
                    failures.append("%s: info %s, laspy %d %s" % (path, got, len(xyz), want))
                classes = {str(c): int((cls == c).sum()) for c in np.unique(cls)}
                if got["classes"] != classes:
                    failures.append("%s: classes %s, laspy %s" % (path, got["classes"], classes))
                red = os.path.join(tmp, "r.xyz")
                out = run(kerrain, "reduce", path, "--cell", "1", "--drop-classes", "255", "--out", red)
                if out.returncode != 0:
                    failures.append("%s: reduce failed: %s" % (path, out.stderr.strip()))
                    continue
                ours = np.loadtxt(red, comments="#", ndmin=2)
                ref = lowest_per_cell(xyz, 1.0)
                ours = ours[np.lexsort((ours[:, 2], ours[:, 1], ours[:, 0]))]
                ref = ref[np.lexsort((ref[:, 2], ref[:, 1], ref[:, 0]))]
                if ours.shape != ref.shape or np.max(np.abs(ours - ref)) > 5e-4:
                    failures.append("%s: reduce gave %s points, numpy %s" % (path, ours.shape, ref.shape))
                print("pf%d .%s: %d points, bounds and %d lowest-per-cell points match laspy"
                      % (fmt, ext, len(xyz), len(ref)))
        # Bad input: truncated LAS and LAZ, an empty file.
        for ext in ("las", "laz"):
            good = os.path.join(tmp, "pf3.%s" % ext)
            bad = os.path.join(tmp, "truncated.%s" % ext)
            data = open(good, "rb").read()
            open(bad, "wb").write(data[: len(data) * 2 // 3])
            cases = [(bad, ": truncated")]
            if ext == "laz":
                # The chunk table (the last 16 bytes here) XORed: its chunk count must be
                # bounded by the file before the laz crate allocates a table of that size.
                xored = os.path.join(tmp, "xored.laz")
                open(xored, "wb").write(data[:-16] + bytes(b ^ 0xFF for b in data[-16:]))
                cases.append((xored, ": corrupt"))
            empty = os.path.join(tmp, "empty.%s" % ext)
            open(empty, "wb").close()
            cases.append((empty, ": truncated"))
            if ext == "laz":
                # Bytes flipped in the compressed points (before the chunk table): each
                # case is a one-line error or points inside the header's bounds (give or
                # take a scale step), never points outside them with exit 0.
                head = laspy.read(good).header
                lo, hi = np.asarray(head.mins) - 0.002, np.asarray(head.maxs) + 0.002
                start, end = head.offset_to_point_data + 8, len(data) - 64
                outcomes = {"error": 0, "inside": 0}
                for k in range(24):
                    at = start + (k * 7919) % (end - start)
                    flip = bytearray(data)
                    flip[at] ^= 0x5A
                    flipped = os.path.join(tmp, "flipped.laz")
                    open(flipped, "wb").write(bytes(flip))
                    out = run(kerrain, "info", "--json", flipped)
                    if out.returncode == 0:
                        b = json.loads(out.stdout)["bounds"]
                        if not (np.all(np.asarray(b[:3]) >= lo) and np.all(np.asarray(b[3:]) <= hi)):
                            failures.append("flipped byte %d: exit 0 with bounds %s outside the header's" % (at, b))
                        outcomes["inside"] += 1
                    elif out.returncode == 1 and len(out.stderr.strip().splitlines()) == 1:
                        outcomes["error"] += 1
                    else:
                        failures.append("flipped byte %d: exit %d, %s" % (at, out.returncode, out.stderr))
                print("flipped LAZ bytes: %d one-line errors, %d reads inside the header's bounds"
                      % (outcomes["error"], outcomes["inside"]))
            for path, needle in cases:
                out = run(kerrain, "info", path)
                lines = out.stderr.strip().splitlines()
                ok = (out.returncode == 1 and len(lines) == 1 and os.path.basename(path) in lines[0]
                      and needle in lines[0] and "panicked" not in out.stderr)
                print("%s: exit %d, %s" % (os.path.basename(path), out.returncode, out.stderr.strip()))
                if not ok:
                    failures.append("%s: expected a one-line error naming the file and '%s'" % (path, needle))
    if failures:
        print("\n".join(["FAIL"] + failures))
        sys.exit(1)
    print("OK: LAS/LAZ point formats 0-10 read as laspy wrote them")


if __name__ == "__main__":
    main()
