#!/usr/bin/env python3
"""Independent check of kerrain's stationary GP against scikit-learn.

For each data set (the paper's artificial terrain from `kerrain synth paper`, and a real
lidar crop in tests/data/):
1. scikit-learn's GaussianProcessRegressor with ConstantKernel * RBF(anisotropic) +
   WhiteKernel, several optimiser restarts, fitted to the same centred heights kerrain
   uses (kerrain's constant mean is the training mean). kerrain runs `--solver dense`
   (exact, untapered: the model sklearn fits).
2. `kerrain predict --method standard` learns its own hyperparameters: its LML must be
   >= sklearn's minus 0.01.
3. `kerrain predict --method standard` with sklearn's hyperparameters fixed (config
   `[stationary] fixed`): means and variances must equal sklearn's to 1e-6.

Usage: check_sklearn.py KERRAIN_BINARY   (exit 1 on any failure)
"""
import os
import subprocess
import sys
import tempfile

import numpy as np
from sklearn.gaussian_process import GaussianProcessRegressor
from sklearn.gaussian_process.kernels import RBF, ConstantKernel, WhiteKernel

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
TOL_LML = 0.01
TOL_PRED = 1e-6


def run(binary, *args):
    r = subprocess.run([binary, *args], capture_output=True, text=True)
    if r.returncode != 0:
        sys.exit(f"kerrain {' '.join(args)} failed: {r.stderr}")


def read_header(path):
    head = {}
    for line in open(path):
        if not line.startswith("#"):
            break
        if line.startswith("# lml "):
            head["lml"] = float(line.split()[2])
        if line.startswith("# hyperparameters:"):
            w = line.split()
            head["hyper"] = [float(w[3]), float(w[5]), float(w[6]), float(w[8])]
    return head


def check(binary, name, train_path, tmp):
    data = np.loadtxt(train_path, comments="#")[:, :3]
    X, y = data[:, :2], data[:, 2]
    ym = y.mean()
    yc = y - ym
    ext = np.ptp(X, axis=0)
    kernel = ConstantKernel(np.var(yc), (1e-6, 1e6)) * RBF(ext / 4, (1e-4, 1e5)) + WhiteKernel(
        0.01 * np.var(yc), (1e-9, 1e3)
    )
    gp = GaussianProcessRegressor(kernel=kernel, n_restarts_optimizer=6, random_state=0, normalize_y=False)
    gp.fit(X, yc)
    k = gp.kernel_
    sf2, sn2 = float(k.k1.k1.constant_value), float(k.k2.noise_level)
    ls = [float(v) for v in np.atleast_1d(k.k1.k2.length_scale)]
    sk_lml = gp.log_marginal_likelihood_value_
    # Queries: the training points and a jittered set around them.
    rng = np.random.default_rng(1)
    Q = np.vstack([X[::7], X[::11] + rng.normal(0, 0.3 * np.median(ext) / np.sqrt(len(X)), (len(X[::11]), 2))])
    qpath = os.path.join(tmp, f"{name}.q")
    np.savetxt(qpath, Q, fmt="%.17g")

    out = os.path.join(tmp, f"{name}.own")
    run(binary, "predict", "--train", train_path, "--at", qpath, "--out", out, "--method", "standard", "--solver", "dense")
    own = read_header(out)
    ok = True
    print(f"{name}: n={len(y)}  sklearn LML {sk_lml:.4f} (sf2 {sf2:.4g}, l {ls[0]:.4g} {ls[1]:.4g}, sn2 {sn2:.4g})")
    print(f"{name}: kerrain LML {own['lml']:.4f} (sf2 {own['hyper'][0]:.4g}, l {own['hyper'][1]:.4g} {own['hyper'][2]:.4g}, sn2 {own['hyper'][3]:.4g})")
    print(f"{name}: LML difference kerrain - sklearn {own['lml'] - sk_lml:+.2e} (must be >= -{TOL_LML})")
    if own["lml"] < sk_lml - TOL_LML:
        print(f"FAIL {name}: kerrain's LML {own['lml']} is below sklearn's {sk_lml} - {TOL_LML}")
        ok = False

    # sklearn adds alpha (1e-10) to the training diagonal: part of the noise it fits with.
    cfg = os.path.join(tmp, f"{name}.toml")
    with open(cfg, "w") as f:
        f.write("[stationary]\n")
        f.write(f"fixed = {{ signal_var = {sf2!r}, length_scales = [{ls[0]!r}, {ls[1]!r}], noise_var = {sn2 + float(gp.alpha)!r} }}\n")
    fixed = os.path.join(tmp, f"{name}.fixed")
    run(binary, "predict", "--train", train_path, "--at", qpath, "--out", fixed, "--method", "standard", "--config", cfg, "--with-noise", "--solver", "dense")
    ours = np.loadtxt(fixed, comments="#")
    mean, std = gp.predict(Q, return_std=True)
    # sklearn's std includes the WhiteKernel noise (not alpha): compare like with like.
    sk_var = std**2 + gp.alpha
    dm = np.max(np.abs(ours[:, 2] - (mean + ym)))
    dv = np.max(np.abs(ours[:, 3] - sk_var))
    print(f"{name}: at sklearn's hyperparameters, max |mean diff| {dm:.2e}, max |variance diff| {dv:.2e}")
    if not (dm <= TOL_PRED and dv <= TOL_PRED):
        print(f"FAIL {name}: predictions differ from sklearn's by more than {TOL_PRED}")
        ok = False
    return ok


def main():
    binary = sys.argv[1]
    with tempfile.TemporaryDirectory() as tmp:
        synth = os.path.join(tmp, "paper")
        run(binary, "synth", "paper", "--noise", "0.2", "--removed", "0.3", "--seed", "7", "--out", synth)
        results = [
            check(binary, "paper-terrain", os.path.join(synth, "train.xyz"), tmp),
            check(binary, "lone-star-crop", os.path.join(ROOT, "tests/data/lone_star_crop.xyz"), tmp),
        ]
    if not all(results):
        sys.exit(1)
    print("sklearn check: ok")


if __name__ == "__main__":
    main()
