#!/usr/bin/env python3
"""How much a reduced point's cell spread says about its error (the premise of a
heteroscedastic nugget), on the shared lone-star scan.

    python3 scripts/mls-spread.py [SHARED_DATA_DIR]   (default ../shared/data)

Reads the raw scan (gh/lone_star_tls/lone-star.laz, laspy) and the shared split's training
points (the lowest point per 0.1 m cell of that scan; the grid origin, ORIGIN below, is the
one the reduced file's header states). Per training point: the count `k` and the spread `s`
(standard deviation) of its cell's lowest level (the cell's heights from the lowest up to
the first gap between consecutive heights larger than 0.5 m, kerrain's levels with
`[mls] level_gap = 0.5`), and
its residual against a plane fitted to its 8 nearest other training points. Prints the
residual by spread class, the rank correlations of the squared residual with `s²`, `s²/k`
(the variance of a level's mean, the nugget a mean reduction would carry) and `k`, and
`s²/k` against the learned noise. numpy, scipy, laspy.
"""

import sys

import laspy
import numpy as np
from scipy.spatial import cKDTree
from scipy.stats import spearmanr

CELL = 0.1
ORIGIN = (515368.600, 4918340.300)
LEVEL_GAP = 0.5


def cell_keys(x, y):
    ix = np.floor((x - ORIGIN[0]) / CELL + 1e-6).astype(np.int64)
    iy = np.floor((y - ORIGIN[1]) / CELL + 1e-6).astype(np.int64)
    return ix * 1_000_003 + iy


class LowestLevels:
    """Per cell of the raw lone-star scan (sorted keys `cells`): its lowest point `lowest`,
    and the count `k` and spread `s` (standard deviation) of its lowest level."""

    def __init__(self, data):
        las = laspy.read(f"{data}/gh/lone_star_tls/lone-star.laz")
        x, y, z = np.asarray(las.x), np.asarray(las.y), np.asarray(las.z)
        key = cell_keys(x, y)
        order = np.lexsort((z, key))
        key, z = key[order], z[order]
        cells, start, count = np.unique(key, return_index=True, return_counts=True)
        cell = np.repeat(np.arange(len(cells)), count)
        # A new level starts where a cell's sorted heights jump by more than LEVEL_GAP: the
        # lowest level is a cell's heights before its first jump.
        jump = np.zeros(len(z), dtype=bool)
        jump[1:] = (np.diff(z) > LEVEL_GAP) & (cell[1:] == cell[:-1])
        jumps = np.cumsum(jump)
        level = jumps == jumps[start][cell]
        self.cells, self.lowest = cells, z[start]
        self.k = np.bincount(cell, weights=level.astype(float))
        mean = np.bincount(cell, weights=z * level) / self.k
        self.s = np.sqrt(np.maximum(np.bincount(cell, weights=z * z * level) / self.k - mean**2, 0.0))

    def find(self, points):
        """Each point's cell index and whether the scan has that cell."""
        key = cell_keys(points[:, 0], points[:, 1])
        pos = np.minimum(np.searchsorted(self.cells, key), len(self.cells) - 1)
        return pos, self.cells[pos] == key


def main():
    data = sys.argv[1] if len(sys.argv) > 1 else "../shared/data"
    levels = LowestLevels(data)
    train = np.loadtxt(f"{data}/gh/lone_star_tls/split/train.xyz")
    pos, found = levels.find(train)
    pos, train = pos[found], train[found]
    k, s = levels.k[pos], levels.s[pos]
    print(f"training points matched to a cell of the raw scan: {found.mean():.4f}")
    print(f"the cell's lowest point is the training height: {np.mean(np.abs(levels.lowest[pos] - train[:, 2]) < 1e-3):.4f}")

    tree = cKDTree(train[:, :2])
    _, near = tree.query(train[:, :2], k=9)
    residual = np.empty(len(train))
    for i, others in enumerate(near[:, 1:]):
        a = np.c_[np.ones(8), train[others, 0] - train[i, 0], train[others, 1] - train[i, 1]]
        plane = np.linalg.lstsq(a, train[others, 2], rcond=None)[0]
        residual[i] = train[i, 2] - plane[0]
    r2 = residual**2

    print()
    print("| spread of the cell's lowest level (m) | share of points | mean points per level | median abs residual (m) | RMS residual (m) | median sd of the level's mean (m) |")
    print("|---|---|---|---|---|---|")
    for lo, hi in [(0, 0.01), (0.01, 0.03), (0.03, 0.1), (0.1, np.inf)]:
        sel = (s >= lo) & (s < hi)
        if not sel.any():
            continue
        print(
            f"| {lo:g}-{hi:g} | {sel.mean():.3f} | {k[sel].mean():.1f} | {np.median(np.abs(residual[sel])):.3f} | "
            f"{np.sqrt(r2[sel].mean()):.3f} | {np.median(s[sel] / np.sqrt(k[sel])):.4f} |"
        )
    print()
    print(
        "Spearman correlation of the squared residual with s²: %.3f, with s²/k: %.3f, with k: %.3f"
        % (spearmanr(r2, s**2)[0], spearmanr(r2, s**2 / k)[0], spearmanr(r2, k)[0])
    )


if __name__ == "__main__":
    main()
