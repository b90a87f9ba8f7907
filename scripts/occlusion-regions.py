#!/usr/bin/env python3
"""MSE per test occlusion of a split made by scripts/make-split.py, for two predictions.

    python3 scripts/occlusion-regions.py SPLIT_DIR A.pred B.pred

SPLIT_DIR holds split.json and test_occluded.xyz; A.pred and B.pred are `kerrain predict
--at SPLIT_DIR/test_occluded.xyz` outputs (x y mean variance, in the same order). Each
occluded point is given to the first shadow wedge (its disc or its radial shadow, as
make-split.py cut them) or rectangle that holds it. Prints a Markdown table: per region the
points, each prediction's MSE, their ratio, the region's share of A's and B's squared
error and each prediction's mean error (prediction - truth). numpy only."""
import json
import sys

import numpy as np


def main():
    split, pa, pb = sys.argv[1:4]
    sp = json.load(open(f"{split}/split.json"))
    te = np.loadtxt(f"{split}/test_occluded.xyz", ndmin=2)
    a, b = np.loadtxt(pa, ndmin=2), np.loadtxt(pb, ndmin=2)
    da, db = a[:, 2] - te[:, 2], b[:, 2] - te[:, 2]
    ea, eb = da**2, db**2
    x, y = te[:, 0], te[:, 1]
    sx, sy = sp["sensor"]
    r, bearing = np.hypot(x - sx, y - sy), np.arctan2(y - sy, x - sx)
    region = np.full(len(te), -1)
    names = []
    for w in sp["wedges"]:
        cx, cy = w["centre"]
        rho, length = w["radius"], w["length"]
        rj, bj = np.hypot(cx - sx, cy - sy), np.arctan2(cy - sy, cx - sx)
        half = np.arcsin(min(1.0, rho / max(rj, 1e-9)))
        dphi = np.angle(np.exp(1j * (bearing - bj)))
        inside = ((np.abs(dphi) <= half) & (r >= rj - rho) & (r <= rj + length)) | (
            np.hypot(x - cx, y - cy) <= rho)
        region[inside & (region < 0)] = len(names)
        names.append(f"wedge {len(names) + 1}")
    for k, rect in enumerate(sp["rectangles"]):
        cx, cy = rect["centre"]
        la, lb = rect["sides"]
        th = rect["heading_rad"]
        u = (x - cx) * np.cos(th) + (y - cy) * np.sin(th)
        v = -(x - cx) * np.sin(th) + (y - cy) * np.cos(th)
        region[(np.abs(u) <= la / 2) & (np.abs(v) <= lb / 2) & (region < 0)] = len(names)
        names.append(f"rectangle {k + 1}")
    print("| region | points | MSE A | MSE B | B / A | share of A's / B's squared error | mean error A / B |")
    print("|---|---|---|---|---|---|---|")
    for k, name in enumerate(names + ["none"]):
        m = region == (k if k < len(names) else -1)
        if not m.any():
            continue
        ma, mb = ea[m].mean(), eb[m].mean()
        print(f"| {name} | {m.sum()} | {ma:.5g} | {mb:.5g} | {mb / ma:.2f} | "
              f"{ea[m].sum() / ea.sum():.2f} / {eb[m].sum() / eb.sum():.2f} | "
              f"{da[m].mean():.4g} / {db[m].mean():.4g} |")
    print(f"| all | {len(te)} | {ea.mean():.5g} | {eb.mean():.5g} | {eb.mean() / ea.mean():.2f} | 1 / 1 | "
          f"{da.mean():.4g} / {db.mean():.4g} |")


if __name__ == "__main__":
    main()
