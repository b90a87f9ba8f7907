#!/usr/bin/env python3
"""Writes the seed files of the mutation test (crates/kerrain-io/tests/mutation.rs) into
tests/data/: small LAS and LAZ files written by laspy + lazrs and MCAP files written by
mcap-ros2-support, so the mutations start from what independent writers produce.

    python3 tests/python/make_seeds.py tests/data

Deterministic (seeded); the files are committed, this script says how they were made.
"""
import math
import os
import sys

import laspy
import numpy as np
from mcap.writer import CompressionType
from mcap_ros2.writer import Writer

sys.path.insert(0, os.path.dirname(__file__))
from check_mcap import CLOUD_DEF, TF_DEF, cloud, tf  # noqa: E402


def las(path, fmt, n, seed):
    rng = np.random.default_rng(seed)
    version = "1.2" if fmt <= 3 else "1.4"
    header = laspy.LasHeader(point_format=fmt, version=version)
    header.scales = [0.01, 0.01, 0.01]
    header.offsets = [500000.0, 4000000.0, 100.0]
    data = laspy.LasData(header)
    data.x = 500000.0 + rng.uniform(0, 20, n)
    data.y = 4000000.0 + rng.uniform(0, 20, n)
    data.z = 100.0 + rng.normal(0, 1, n)
    data.classification = rng.choice([1, 2, 7], n).astype(np.uint8)
    data.write(path)


def mcap(path, compression, seed):
    rng = np.random.default_rng(seed)
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=1024, compression=compression)
        cs = w.register_msgdef("sensor_msgs/msg/PointCloud2", CLOUD_DEF)
        ts = w.register_msgdef("tf2_msgs/msg/TFMessage", TF_DEF)
        w.write_message("/tf_static", ts, {"transforms": [tf("map", "lidar", 0.0, (1.0, 2.0, 0.5), math.radians(20))]}, log_time=0)
        for k, t in enumerate([1.0, 2.0]):
            pts = rng.uniform(-5, 5, (24, 3))
            pts[::11] = np.nan
            w.write_message("/points", cs, cloud(pts, "lidar", t), log_time=int(t * 1e9), sequence=k)
        w.finish()


def main():
    out = sys.argv[1]
    las(os.path.join(out, "seed-f1.las"), 1, 40, 1)
    las(os.path.join(out, "seed-f1.laz"), 1, 60, 2)
    las(os.path.join(out, "seed-f6.laz"), 6, 60, 3)
    mcap(os.path.join(out, "seed-zstd.mcap"), CompressionType.ZSTD, 4)
    mcap(os.path.join(out, "seed-lz4.mcap"), CompressionType.LZ4, 5)


if __name__ == "__main__":
    main()
