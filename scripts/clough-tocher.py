#!/usr/bin/env python3
"""TIN against a C1 cubic (Clough-Tocher) interpolation on the real splits: does curvature
carried in from a gap's edges predict the held-out points better than linear interpolation?

    python3 scripts/clough-tocher.py SPLIT_DIR...

Each SPLIT_DIR holds train.xyz, test.xyz and, when present, test_occluded.xyz (as made by
scripts/make-split.py). scipy's LinearNDInterpolator (TIN) and CloughTocher2DInterpolator on
the training points; prints per split the MSE of both over all test points and over the
occluded ones (points outside the hull skipped), and the cubic's over TIN's."""
import sys

import numpy as np
from scipy.interpolate import CloughTocher2DInterpolator, LinearNDInterpolator


def main():
    print("| split | TIN MSE | cubic MSE | cubic / TIN | TIN MSE occluded | cubic MSE occluded | cubic / TIN occluded |")
    print("|---|---|---|---|---|---|---|")
    for d in sys.argv[1:]:
        train = np.loadtxt(f"{d}/train.xyz")
        origin = train[:, :2].mean(0)
        tin = LinearNDInterpolator(train[:, :2] - origin, train[:, 2])
        cubic = CloughTocher2DInterpolator(train[:, :2] - origin, train[:, 2])
        cells = []
        for name in ["test.xyz", "test_occluded.xyz"]:
            try:
                test = np.loadtxt(f"{d}/{name}", ndmin=2)
            except OSError:
                cells += ["—"] * 3
                continue
            a, b = tin(test[:, :2] - origin), cubic(test[:, :2] - origin)
            ok = np.isfinite(a) & np.isfinite(b)
            ea, eb = np.mean((a[ok] - test[ok, 2]) ** 2), np.mean((b[ok] - test[ok, 2]) ** 2)
            cells += ["%.4g" % ea, "%.4g" % eb, "%.2f" % (eb / ea)]
        print(f"| {d} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
