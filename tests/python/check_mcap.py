#!/usr/bin/env python3
"""kerrain reads ROS 2 PointCloud2 MCAP files written by an independent writer (Python
`mcap` + `mcap-ros2-support`) with exactly the points written, and rejects bad ones.

    python3 tests/python/check_mcap.py target/release/kerrain

The good file: zstd chunks; topic /points with 3 clouds of FLOAT32 x, y, z plus an
`intensity` field and 4 bytes of padding (point_step 20), NaN points that must be skipped,
in frame `lidar`; /points64 with one FLOAT64 cloud in frame `map`; /tf_static map <- base
(yaw 30 degrees, offset) and /tf base <- lidar at two stamps. Checked: `kerrain info --json`
counts and bounds in the clouds' own frames, and `kerrain reduce --frame map` (tiny cells, so
every point survives) against the transforms numpy applies. Bad files: truncated, wrong
schema on a chosen topic, missing z field, empty file.
"""
import json
import math
import os
import subprocess
import sys
import tempfile

import numpy as np
from mcap_ros2.writer import Writer

TIME = "int32 sec\nuint32 nanosec\n"
HEADER = "builtin_interfaces/Time stamp\nstring frame_id\n"
POINT_FIELD = ("uint8 INT8=1\nuint8 UINT8=2\nuint8 INT16=3\nuint8 UINT16=4\nuint8 INT32=5\n"
               "uint8 UINT32=6\nuint8 FLOAT32=7\nuint8 FLOAT64=8\n"
               "string name\nuint32 offset\nuint8 datatype\nuint32 count\n")
SEP = "=" * 80 + "\n"
CLOUD_DEF = ("std_msgs/Header header\nuint32 height\nuint32 width\nsensor_msgs/PointField[] fields\n"
             "bool is_bigendian\nuint32 point_step\nuint32 row_step\nuint8[] data\nbool is_dense\n"
             + SEP + "MSG: std_msgs/Header\n" + HEADER + SEP + "MSG: builtin_interfaces/Time\n" + TIME
             + SEP + "MSG: sensor_msgs/PointField\n" + POINT_FIELD)
TF_DEF = ("geometry_msgs/TransformStamped[] transforms\n" + SEP + "MSG: geometry_msgs/TransformStamped\n"
          "std_msgs/Header header\nstring child_frame_id\nTransform transform\n"
          + SEP + "MSG: std_msgs/Header\n" + HEADER + SEP + "MSG: builtin_interfaces/Time\n" + TIME
          + SEP + "MSG: geometry_msgs/Transform\nVector3 translation\nQuaternion rotation\n"
          + SEP + "MSG: geometry_msgs/Vector3\nfloat64 x\nfloat64 y\nfloat64 z\n"
          + SEP + "MSG: geometry_msgs/Quaternion\nfloat64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1\n")


def stamp(t):
    return {"sec": int(t), "nanosec": int(round((t - int(t)) * 1e9))}


def cloud(points, frame, t, f64=False, fields=("x", "y", "z")):
    """points: N x 3. FLOAT32 layout x y z intensity pad (20 bytes), FLOAT64 x y z (24)."""
    n = len(points)
    if f64:
        step, dt, size = 24, 8, 8
        data = np.asarray(points, "<f8").tobytes()
    else:
        step, dt, size = 20, 7, 4
        rec = np.zeros(n, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("i", "<f4"), ("pad", "V4")])
        rec["x"], rec["y"], rec["z"] = points[:, 0], points[:, 1], points[:, 2]
        rec["i"] = np.arange(n)
        data = rec.tobytes()
    pf = [{"name": name, "offset": k * size, "datatype": dt, "count": 1} for k, name in enumerate(fields)]
    if not f64:
        pf.append({"name": "intensity", "offset": 12, "datatype": 7, "count": 1})
    return {"header": {"stamp": stamp(t), "frame_id": frame}, "height": 1, "width": n, "fields": pf,
            "is_bigendian": False, "point_step": step, "row_step": step * n, "data": data,
            "is_dense": False}


def tf(parent, child, t, xyz, yaw):
    return {"header": {"stamp": stamp(t), "frame_id": parent}, "child_frame_id": child,
            "transform": {"translation": {"x": xyz[0], "y": xyz[1], "z": xyz[2]},
                          "rotation": {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)}}}


def rigid(xyz, yaw, p):
    c, s = math.cos(yaw), math.sin(yaw)
    return np.column_stack([c * p[:, 0] - s * p[:, 1] + xyz[0], s * p[:, 0] + c * p[:, 1] + xyz[1], p[:, 2] + xyz[2]])


def run(kerrain, *args):
    return subprocess.run([kerrain, *args], capture_output=True, text=True)


def main():
    kerrain = sys.argv[1]
    rng = np.random.default_rng(7)
    failures = []
    with tempfile.TemporaryDirectory() as tmp:
        good = os.path.join(tmp, "robot.mcap")
        static = ((100.0, 200.0, 5.0), math.radians(30))
        dynamic = {1.0: ((1.0, 0.0, 0.5), 0.0), 2.0: ((2.0, 0.5, 0.5), math.radians(10))}
        expected, raw = [], []
        with open(good, "wb") as f:
            w = Writer(f, chunk_size=4096)
            cs = w.register_msgdef("sensor_msgs/msg/PointCloud2", CLOUD_DEF)
            ts = w.register_msgdef("tf2_msgs/msg/TFMessage", TF_DEF)
            w.write_message("/tf_static", ts, {"transforms": [tf("map", "base", 0.0, *static)]}, log_time=0)
            for t, (xyz, yaw) in dynamic.items():
                w.write_message("/tf", ts, {"transforms": [tf("base", "lidar", t, xyz, yaw)]}, log_time=int(t * 1e9))
            for k, t in enumerate([1.5, 2.5, 3.0]):
                pts = rng.uniform(-20, 20, (400, 3)).astype(np.float32).astype(np.float64)
                pts[::37] = np.nan
                w.write_message("/points", cs, cloud(pts, "lidar", t), log_time=int(t * 1e9), sequence=k)
                ok = pts[np.all(np.isfinite(pts), axis=1)]
                raw.append(ok)
                link = dynamic[1.0] if t < 2.0 else dynamic[2.0]
                expected.append(rigid(*static, rigid(*link, ok)))
            pts64 = rng.uniform(0, 10, (50, 3)) + [300.0, 400.0, 10.0]
            w.write_message("/points64", cs, cloud(pts64, "map", 3.0, f64=True), log_time=int(3e9))
            raw.append(pts64)
            expected.append(pts64)
            w.finish()
        allraw, allexp = np.vstack(raw), np.vstack(expected)
        out = run(kerrain, "info", "--json", good)
        if out.returncode != 0:
            failures.append("info failed: " + out.stderr)
        else:
            got = json.loads(out.stdout)
            want = np.r_[allraw.min(0), allraw.max(0)]
            if got["points"] != len(allraw) or np.max(np.abs(np.array(got["bounds"]) - want)) > 1e-9:
                failures.append("info: %s vs %d %s" % (got, len(allraw), want))
            print("info: %d points in %d clouds, topics %s" % (got["points"], 4, got["topics"]))
        red = os.path.join(tmp, "map.xyz")
        out = run(kerrain, "reduce", good, "--frame", "map", "--cell", "0.0001", "--out", red)
        if out.returncode != 0:
            failures.append("reduce --frame map failed: " + out.stderr)
        else:
            ours = np.loadtxt(red, comments="#", ndmin=2)
            key = lambda a: a[np.lexsort((a[:, 2], a[:, 1], a[:, 0]))]
            if ours.shape != allexp.shape or np.max(np.abs(key(ours) - key(np.round(allexp, 3)))) > 2e-3:
                failures.append("reduce --frame map: %s points vs %s" % (ours.shape, allexp.shape))
            else:
                print("reduce --frame map: %d points match the numpy transforms to 2e-3 m" % len(ours))
        out = run(kerrain, "info", "--json", good)
        # Bad input.
        data = open(good, "rb").read()
        trunc = os.path.join(tmp, "truncated.mcap")
        open(trunc, "wb").write(data[: len(data) // 2])
        empty = os.path.join(tmp, "empty.mcap")
        open(empty, "wb").close()
        noz = os.path.join(tmp, "noz.mcap")
        with open(noz, "wb") as f:
            w = Writer(f)
            cs = w.register_msgdef("sensor_msgs/msg/PointCloud2", CLOUD_DEF)
            w.write_message("/points", cs, cloud(np.zeros((3, 3)), "map", 1.0, fields=("x", "y", "w")), log_time=1)
            w.finish()
        # Hostile clouds: sizes that do not fit the data, a duplicate field, a zero
        # quaternion, a corrupted zstd chunk.
        def one(name, msg, tf_msg=None):
            path = os.path.join(tmp, name)
            with open(path, "wb") as f:
                w = Writer(f)
                cs = w.register_msgdef("sensor_msgs/msg/PointCloud2", CLOUD_DEF)
                if tf_msg:
                    ts = w.register_msgdef("tf2_msgs/msg/TFMessage", TF_DEF)
                    w.write_message("/tf_static", ts, tf_msg, log_time=0)
                w.write_message("/points", cs, msg, log_time=1)
                w.finish()
            return path
        base = cloud(np.ones((1, 3)), "lidar", 1.0)
        wrap = one("wrap.mcap", dict(base, height=2**32 - 1, width=2**30 + 1, row_step=2**32 - 1))
        huge = one("huge.mcap", dict(base, height=2**32 - 1, width=1, row_step=0))
        alias = one("alias.mcap", dict(base, height=30_000_000, width=1, row_step=0))
        dup = dict(base, fields=base["fields"] + [{"name": "x", "offset": 12, "datatype": 7, "count": 1}])
        dup = one("dup.mcap", dup)
        zero_q = tf("map", "lidar", 0.0, (0.0, 0.0, 0.0), 0.0)
        zero_q["transform"]["rotation"] = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 0.0}
        zq = one("zeroq.mcap", base, {"transforms": [zero_q]})
        flipped = os.path.join(tmp, "flipped.mcap")
        b = bytearray(data)
        b[len(b) // 3] ^= 0x40
        open(flipped, "wb").write(bytes(b))
        cases = [(["info", trunc], "truncated"), (["info", empty], "truncated"),
                 (["info", noz], "no field 'z'"),
                 (["info", wrap], "is shorter than width 1073741825"),
                 (["info", huge], "row_step 0 is shorter"),
                 (["info", alias], "row_step 0 is shorter"),
                 (["info", dup], "field 'x' appears twice"),
                 (["reduce", zq, "--frame", "map", "--out", os.path.join(tmp, "o.xyz")], "not a rotation"),
                 (["reduce", good, "--fixed-transform=0,0,0,0,0,0,0", "--out", os.path.join(tmp, "o.xyz")],
                  "not a rotation"),
                 (["info", flipped], "corrupt"),
                 (["reduce", good, "--topics", "/tf", "--out", os.path.join(tmp, "o.xyz")],
                  "expected sensor_msgs/msg/PointCloud2"),
                 (["reduce", good, "--frame", "earth", "--out", os.path.join(tmp, "o.xyz")], "no transform")]
        for args, needle in cases:
            out = run(kerrain, *args)
            lines = out.stderr.strip().splitlines()
            print("%s: exit %d, %s" % (" ".join(args[:2]), out.returncode, out.stderr.strip()))
            if not (out.returncode == 1 and len(lines) == 1 and needle in lines[0] and "panicked" not in out.stderr):
                failures.append("%s: expected a one-line error with '%s'" % (args, needle))
        if os.path.exists(os.path.join(tmp, "o.xyz")):
            failures.append("a failed reduce left its output file")
    if failures:
        print("\n".join(["FAIL"] + failures))
        sys.exit(1)
    print("OK: PointCloud2 MCAP read as mcap-ros2-support wrote it")


if __name__ == "__main__":
    main()
