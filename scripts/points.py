#!/usr/bin/env python3
"""Small point-file helpers shared by the results scripts (numpy only).

  points.py crop SPLIT_DIR X0 Y0 W OUT_PREFIX   train/test points of a split inside the
                                                square [X0, X0+W) x [Y0, Y0+W) ->
                                                OUT_PREFIX{train,test}.xyz
  points.py mse PRED TRUTH                      MSE of column 3 (mean) against column 3 (z)
"""
import sys

import numpy as np


def main():
    cmd, args = sys.argv[1], sys.argv[2:]
    if cmd == "crop":
        split, x0, y0, w, prefix = args[0], float(args[1]), float(args[2]), float(args[3]), args[4]
        for name in ("train", "test"):
            a = np.loadtxt(f"{split}/{name}.xyz", comments="#")
            m = (a[:, 0] >= x0) & (a[:, 0] < x0 + w) & (a[:, 1] >= y0) & (a[:, 1] < y0 + w)
            np.savetxt(f"{prefix}{name}.xyz", a[m], fmt="%.3f")
    elif cmd == "mse":
        p = np.loadtxt(args[0], comments="#")
        t = np.loadtxt(args[1], comments="#")
        print("%.6f" % np.mean((p[:, 2] - t[:, 2]) ** 2))
    else:
        sys.exit(f"unknown command {cmd!r}")


if __name__ == "__main__":
    main()
