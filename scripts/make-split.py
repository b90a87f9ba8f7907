#!/usr/bin/env python3
"""Seeded train/test split of an `x y z [...]` point file, imitating a ground robot's occlusions.

    python3 scripts/make-split.py IN.xyz OUTDIR [--seed N] [--class C] [--crop XMIN,YMIN,XMAX,YMAX]

Writes OUTDIR/{train,test,test_occluded,test_random}.xyz (`x y z`, 3 decimals) and
OUTDIR/split.json (every parameter and count). numpy only; same input + seed -> same bytes.

Removal (sizes scale with D, the diagonal of the points' bounding box), the same shape of
removal as ../shared/data/gh/scripts/make_split.py so all splits are comparable:
  * 4 shadow wedges: a disc of radius U(0.015, 0.03) D on a random point 0.08-0.25 D from a
    virtual sensor at the point nearest the median x, y, plus its radial shadow of length
    U(0.15, 0.30) D seen from the sensor;
  * 2 rotated rectangles U(0.05, 0.12) D x U(0.03, 0.07) D (parked vehicles);
  * 20 % of the remaining points at random.
`--class C` keeps only points whose 4th column equals C (ASPRS 2 = ground); `--crop` keeps
the points inside a box first (to make a large file a quick test).
"""
import argparse
import json
import os

import numpy as np


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("input")
    ap.add_argument("outdir")
    ap.add_argument("--seed", type=int, default=2007)
    ap.add_argument("--class", dest="cls", type=int, default=None)
    ap.add_argument("--crop", default=None)
    a = ap.parse_args()

    data = np.loadtxt(a.input, comments="#", ndmin=2)
    if a.cls is not None:
        data = data[data[:, 3].astype(int) == a.cls]
    if a.crop:
        x0, y0, x1, y1 = (float(v) for v in a.crop.split(","))
        inside = (data[:, 0] >= x0) & (data[:, 0] <= x1) & (data[:, 1] >= y0) & (data[:, 1] <= y1)
        data = data[inside]
    xyz = data[:, :3]
    x, y = xyz[:, 0], xyz[:, 1]
    n = len(xyz)
    rng = np.random.default_rng(a.seed)
    diag = float(np.hypot(np.ptp(x), np.ptp(y)))

    centre = int(np.argmin((x - np.median(x)) ** 2 + (y - np.median(y)) ** 2))
    sx, sy = float(x[centre]), float(y[centre])
    r = np.hypot(x - sx, y - sy)
    bearing = np.arctan2(y - sy, x - sx)

    occluded = np.zeros(n, dtype=bool)
    ring = np.flatnonzero((r >= 0.08 * diag) & (r <= 0.25 * diag))
    wedges = []
    for _ in range(4):
        j = int(rng.choice(ring))
        rho = float(rng.uniform(0.015, 0.03) * diag)
        length = float(rng.uniform(0.15, 0.30) * diag)
        half = float(np.arcsin(min(1.0, rho / max(r[j], 1e-9))))
        dphi = np.angle(np.exp(1j * (bearing - bearing[j])))
        shadow = (np.abs(dphi) <= half) & (r >= r[j] - rho) & (r <= r[j] + length)
        disc = np.hypot(x - x[j], y - y[j]) <= rho
        occluded |= shadow | disc
        wedges.append({"centre": [float(x[j]), float(y[j])], "radius": rho, "length": length})
    rectangles = []
    for _ in range(2):
        j = int(rng.integers(n))
        la = float(rng.uniform(0.05, 0.12) * diag)
        lb = float(rng.uniform(0.03, 0.07) * diag)
        th = float(rng.uniform(0.0, np.pi))
        u = (x - x[j]) * np.cos(th) + (y - y[j]) * np.sin(th)
        v = -(x - x[j]) * np.sin(th) + (y - y[j]) * np.cos(th)
        occluded |= (np.abs(u) <= la / 2) & (np.abs(v) <= lb / 2)
        rectangles.append({"centre": [float(x[j]), float(y[j])], "sides": [la, lb], "heading_rad": th})
    rest = np.flatnonzero(~occluded)
    rand = np.zeros(n, dtype=bool)
    rand[rng.choice(rest, size=int(round(0.2 * len(rest))), replace=False)] = True

    os.makedirs(a.outdir, exist_ok=True)
    note = "# made by: scripts/make-split.py %s %s --seed %d%s%s\n" % (
        os.path.basename(a.input), a.outdir, a.seed,
        "" if a.cls is None else " --class %d" % a.cls, "" if not a.crop else " --crop " + a.crop)
    for name, mask in [("train", ~occluded & ~rand), ("test", occluded | rand),
                       ("test_occluded", occluded), ("test_random", rand)]:
        with open(os.path.join(a.outdir, name + ".xyz"), "w") as f:
            f.write(note)
            f.write("# columns: x y z\n")
            np.savetxt(f, xyz[mask], fmt="%.3f")
    info = {"input": os.path.basename(a.input), "seed": a.seed, "class": a.cls, "crop": a.crop,
            "points": n, "diagonal_m": diag, "sensor": [sx, sy], "wedges": wedges,
            "rectangles": rectangles, "train": int((~occluded & ~rand).sum()),
            "test_occluded": int(occluded.sum()), "test_random": int(rand.sum())}
    with open(os.path.join(a.outdir, "split.json"), "w") as f:
        json.dump(info, f, indent=1, sort_keys=True)
        f.write("\n")
    print("%s: %d points -> %d train, %d occluded, %d random" % (
        a.outdir, n, info["train"], info["test_occluded"], info["test_random"]))


if __name__ == "__main__":
    main()
