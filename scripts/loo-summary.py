#!/usr/bin/env python3
"""Leave-one-dataset-out table for scripts/loo-defaults.sh: OUT_DIR KEY CRITERION VALUE... -> markdown.

CRITERION `mse`: a value's score on a set of splits is the geometric mean of its MSE ratios
(the default model's MSE over the best of TIN, IDW and the stationary GP on the same split,
docs/results/real-<split>.json, written by scripts/real-splits.sh); `nlpd`: the mean NLPD;
`cover`: the mean distance of the 2-sigma coverage (with noise) from 0.95. Lower is better. For each split, the value with the best score on the other splits is
scored on it."""
import json
import math
import sys

SPLITS = ["lone-star", "autzen", "topography", "hexbin", "nebraska", "jacksboro"]
# The coverage the `cover` criterion aims at: what 2 sd of a calibrated variance cover.
COVERED = 0.95


def gmean(xs):
    return math.exp(sum(math.log(x) for x in xs) / len(xs))


def main():
    out, key, by, values = sys.argv[1], sys.argv[2], sys.argv[3], sys.argv[4:]
    best, best_occ = {}, {}
    for s in SPLITS:
        m = {r["method"]: r for r in json.load(open(f"docs/results/real-{s}.json"))["methods"]}
        best[s] = min(m[k]["mse"] for k in ("tin", "idw", "standard"))
        best_occ[s] = min(m[k]["mse_occluded"] for k in ("tin", "idw", "standard"))
    ratio, ratio_occ, cover, nlpd = {}, {}, {}, {}
    for v in values:
        for s in SPLITS:
            r = [x for x in json.load(open(f"{out}/{key}/{v}/{s}.json"))["methods"] if x["method"] == "adaptive"][0]
            ratio[v, s] = r["mse"] / best[s]
            ratio_occ[v, s] = r["mse_occluded"] / best_occ[s]
            cover[v, s] = r["cover2"]
            nlpd[v, s] = r["nlpd"]

    def score(v, splits):
        if by == "mse":
            return gmean([ratio[v, t] for t in splits])
        if by == "cover":
            return sum(abs(cover[v, t] - COVERED) for t in splits) / len(splits)
        return sum(nlpd[v, t] for t in splits) / len(splits)

    what = {
        "mse": "geometric-mean MSE ratio",
        "nlpd": "mean NLPD",
        "cover": f"mean distance of the 2-sigma coverage from {COVERED}",
    }[by]
    print(f"## `two_scale.{key}`" + (", by coverage" if by == "cover" else "") + "\n")
    print(f"`scripts/loo-defaults.sh {key} {' '.join(values)}`; chosen by the {what}.\n")
    if by == "mse":
        print("| value | " + " | ".join(SPLITS) + " | geometric mean |")
        print("|---" * (len(SPLITS) + 2) + "|")
        for v in values:
            cells = ["%.3f / %.3f" % (ratio[v, s], ratio_occ[v, s]) for s in SPLITS]
            g = (gmean([ratio[v, s] for s in SPLITS]), gmean([ratio_occ[v, s] for s in SPLITS]))
            print(f"| {v} | " + " | ".join(cells) + " | %.3f / %.3f |" % g)
    else:
        print("Cover 2σ / NLPD per split (the MSEs do not change with it):\n")
        print("| value | " + " | ".join(SPLITS) + f" | {what} |")
        print("|---" * (len(SPLITS) + 2) + "|")
        for v in values:
            cells = ["%.3f / %.3f" % (cover[v, s], nlpd[v, s]) for s in SPLITS]
            print(f"| {v} | " + " | ".join(cells) + " | %.3f |" % score(v, SPLITS))
    print(f"\nLeave one out: for each split, the value with the best {what} on the other five,")
    print("scored on the held-out split.\n")
    print("| held-out split | value chosen on the others | ratio | ratio occluded | cover 2σ | NLPD |")
    print("|---|---|---|---|---|---|")
    loo, loo_occ = [], []
    for s in SPLITS:
        others = [t for t in SPLITS if t != s]
        v = min(values, key=lambda v: score(v, others))
        loo.append(ratio[v, s])
        loo_occ.append(ratio_occ[v, s])
        print(f"| {s} | {v} | %.3f | %.3f | %.3f | %.3f |" % (ratio[v, s], ratio_occ[v, s], cover[v, s], nlpd[v, s]))
    print("| **geometric mean** | | **%.3f** | **%.3f** | | |" % (gmean(loo), gmean(loo_occ)))
    v = min(values, key=lambda v: score(v, SPLITS))
    print(f"\nOn all six splits the best value is {v}.")


if __name__ == "__main__":
    main()
