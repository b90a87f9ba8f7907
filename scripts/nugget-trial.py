#!/usr/bin/env python3
"""Does a heteroscedastic nugget help? An independent GP (scikit-learn) on windows of the
shared lone-star split, with and without a per-point noise taken from the spread of each
training point's multi-level surface cell.

    python3 scripts/nugget-trial.py [SHARED_DATA_DIR]   (default ../shared/data)

The spread `s` and count `k` of a training point's cell's lowest level come from the raw
scan by scripts/mls-spread.py's `LowestLevels` (0.1 m cells, levels split at gaps over
0.5 m). In each
of WINDOWS seeded windows (centred on held-out random points), a GP with a constant times
squared-exponential kernel plus white noise is fitted by maximum likelihood on the
training points within RADIUS, once per nugget:

- `none`: the white noise alone (one noise for every point, as kerrain's fine GP);
- `s2`: white noise plus `s²` at each training point;
- `s2/k`: white noise plus `s²/k` (the variance of a level's mean).

Each predicts the split's held-out random points within RADIUS / 2 of the centre (the
points near the data, where a nugget can matter); the predictive variance includes the
fitted white noise, and in two more columns also the held-out point's own cell's `s²` or
`s²/k` (what a map cell with points knows of itself). Prints MSE, 2-sigma coverage and mean
NLPD per nugget, pooled over the windows. numpy, scipy, scikit-learn, laspy.
"""

import importlib.util
import os
import sys

import numpy as np
from scipy.spatial import cKDTree
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

WINDOWS = 16
RADIUS = 3.0
SEED = 7

spec = importlib.util.spec_from_file_location(
    "mls_spread", os.path.join(os.path.dirname(__file__), "mls-spread.py")
)
mls_spread = importlib.util.module_from_spec(spec)
spec.loader.exec_module(mls_spread)


def main():
    data = sys.argv[1] if len(sys.argv) > 1 else "../shared/data"
    split = f"{data}/gh/lone_star_tls/split"
    train = np.loadtxt(f"{split}/train.xyz")
    test = np.loadtxt(f"{split}/test_random.xyz")
    levels = mls_spread.LowestLevels(data)

    def count_and_spread(points):
        """`k` and `s` of each point's raw-scan cell (1 and 0 where the scan has none)."""
        pos, found = levels.find(points)
        return np.where(found, levels.k[pos], 1.0), np.where(found, levels.s[pos], 0.0), found

    k, s, matched = count_and_spread(train)
    print(f"training points matched to a raw-scan cell: {matched.mean():.4f}")
    k_test, s_test, _ = count_and_spread(test)

    train_tree = cKDTree(train[:, :2])
    test_tree = cKDTree(test[:, :2])
    rng = np.random.default_rng(SEED)
    centres = test[rng.choice(len(test), WINDOWS, replace=False), :2]
    nuggets = {"none": np.zeros(len(train)), "s2": s**2, "s2/k": s**2 / k}
    own = [s_test**2, s_test**2 / k_test]
    scores = {name: [] for name in nuggets}
    for w, c in enumerate(centres):
        ti = np.array(train_tree.query_ball_point(c, RADIUS))
        qi = np.array(test_tree.query_ball_point(c, RADIUS / 2))
        if len(ti) < 50 or len(qi) == 0:
            continue
        x, y = train[ti, :2] - c, train[ti, 2]
        mean = y.mean()
        xq, yq = test[qi, :2] - c, test[qi, 2]
        line = []
        for name, nugget in nuggets.items():
            kernel = ConstantKernel(1.0, (1e-4, 1e4)) * RBF(0.5, (0.02, 20.0)) + WhiteKernel(
                1e-3, (1e-7, 1e2)
            )
            gp = GaussianProcessRegressor(kernel, alpha=nugget[ti] + 1e-8, random_state=0)
            gp.fit(x, y - mean)
            mu, sd = gp.predict(xq, return_std=True)
            err = mu + mean - yq
            scores[name].append(np.c_[err, sd, *(np.sqrt(sd**2 + o[qi]) for o in own)])
            line.append(f"{name} {np.mean(err**2):.4f}")
        print(f"window {w}: {len(ti)} training, {len(qi)} held out; MSE " + ", ".join(line))
    print()
    print(
        "| nugget | held-out points | MSE | cover 2σ / mean NLPD | the same with the point's own s² added"
        " | with its own s²/k added |"
    )
    print("|---|---|---|---|---|---|")
    for name, parts in scores.items():
        e = np.concatenate(parts)
        err = e[:, 0]
        cells = [f"{np.mean(err**2):.4f}"]
        for sd in e[:, 1:].T:
            nlpd = 0.5 * np.log(2 * np.pi * sd**2) + 0.5 * (err / sd) ** 2
            cells.append(f"{np.mean(np.abs(err) <= 2 * sd):.3f} / {np.mean(nlpd):.3f}")
        print(f"| {name} | {len(err)} | " + " | ".join(cells) + " |")


if __name__ == "__main__":
    main()
