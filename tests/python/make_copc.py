#!/usr/bin/env python3
"""COPC files written by copclib (PyPI), independently of kerrain and the `las` crate.

    python3 tests/python/make_copc.py tests/data

writes `seed-copc.copc.laz`: the 623 points of tests/data/lone_star_crop.xyz (class 2) in a
three-level octree (`write_copc`). check_copc.py uses `write_copc` at test time.
"""
import os
import sys

import copclib as copc
import numpy as np


def write_copc(path, pts):
    lo, hi = pts.min(0), pts.max(0)
    centre = (lo + hi) / 2
    half = float((hi - lo).max() / 2 + 1.0)
    offset = copc.Vector3(*[float(v) for v in np.floor(lo)])
    cfg = copc.CopcConfigWriter(6, copc.Vector3(0.001, 0.001, 0.001), offset, "")
    writer = copc.FileWriter(path, cfg)
    header = writer.copc_config.las_header
    header.min, header.max = copc.Vector3(*lo), copc.Vector3(*hi)
    info = writer.copc_config.copc_info
    info.center_x, info.center_y, info.center_z = [float(v) for v in centre]
    info.halfsize = half
    info.spacing = 2 * half / 128
    index = np.arange(len(pts))
    depth = np.where(index % 16 == 0, 0, np.where(index % 4 == 0, 1, 2))
    nodes = {}
    for i, p in enumerate(pts):
        n = 2 ** int(depth[i])
        k = np.floor((p - (centre - half)) / (2 * half / n)).astype(int).clip(0, n - 1)
        nodes.setdefault((int(depth[i]), *map(int, k)), []).append(i)
    for key in sorted(nodes):
        points = copc.Points(header)
        for i in nodes[key]:
            q = points.CreatePoint()
            q.x, q.y, q.z = map(float, pts[i])
            q.classification = 2
            q.return_number, q.number_of_returns = 1, 1
            points.AddPoint(q)
        writer.AddNode(copc.VoxelKey(*key), points)
    writer.Close()
    levels = {}
    for key, members in nodes.items():
        nodes_, points_ = levels.get(key[0], (0, 0))
        levels[key[0]] = (nodes_ + 1, points_ + len(members))
    return levels


def main():
    data = sys.argv[1] if len(sys.argv) > 1 else "tests/data"
    pts = np.loadtxt(os.path.join(data, "lone_star_crop.xyz"), comments="#", ndmin=2)[:, :3]
    levels = write_copc(os.path.join(data, "seed-copc.copc.laz"), pts)
    print("seed-copc.copc.laz: %d points, octree levels (nodes, points) %s" % (len(pts), levels))


if __name__ == "__main__":
    main()
