#!/usr/bin/env python3
"""Leave-one-dataset-out table for scripts/loo-defaults.sh: OUT_DIR BLOCK... -> markdown.

Ratios are the default model's MSE over the best of TIN, IDW and the stationary GP on the
same split (docs/results/real-<split>.json, written by scripts/real-splits.sh)."""
import json
import math
import sys

SPLITS = ["lone-star", "autzen", "topography", "hexbin", "nebraska", "jacksboro"]


def gmean(xs):
    return math.exp(sum(math.log(x) for x in xs) / len(xs))


def main():
    out, blocks = sys.argv[1], sys.argv[2:]
    best, best_occ = {}, {}
    for s in SPLITS:
        m = {r["method"]: r for r in json.load(open(f"docs/results/real-{s}.json"))["methods"]}
        best[s] = min(m[k]["mse"] for k in ("tin", "idw", "standard"))
        best_occ[s] = min(m[k]["mse_occluded"] for k in ("tin", "idw", "standard"))
    ratio, ratio_occ, cover = {}, {}, {}
    for b in blocks:
        for s in SPLITS:
            r = [x for x in json.load(open(f"{out}/{b}/{s}.json"))["methods"] if x["method"] == "adaptive"][0]
            ratio[b, s] = r["mse"] / best[s]
            ratio_occ[b, s] = r["mse_occluded"] / best_occ[s]
            cover[b, s] = r["cover2"]
    print("# Leave-one-dataset-out: the default model's block size\n")
    print("Made by `scripts/loo-defaults.sh " + " ".join(blocks) + "`. Ratio: the default model's MSE over")
    print("the best of TIN, IDW and the stationary GP on the split (all test points / occluded ones).\n")
    print("| block (spacings) | " + " | ".join(SPLITS) + " | geometric mean |")
    print("|---" * (len(SPLITS) + 2) + "|")
    for b in blocks:
        cells = ["%.3f / %.3f" % (ratio[b, s], ratio_occ[b, s]) for s in SPLITS]
        g = (gmean([ratio[b, s] for s in SPLITS]), gmean([ratio_occ[b, s] for s in SPLITS]))
        print(f"| {b} | " + " | ".join(cells) + " | %.3f / %.3f |" % g)
    print("\nLeave one out: for each split, the block with the best geometric-mean ratio (all test")
    print("points) on the other five, scored on the held-out split.\n")
    print("| held-out split | block chosen on the others | ratio | ratio occluded | cover 2σ |")
    print("|---|---|---|---|---|")
    loo, loo_occ = [], []
    for s in SPLITS:
        others = [t for t in SPLITS if t != s]
        b = min(blocks, key=lambda b: gmean([ratio[b, t] for t in others]))
        loo.append(ratio[b, s])
        loo_occ.append(ratio_occ[b, s])
        print(f"| {s} | {b} | %.3f | %.3f | %.3f |" % (ratio[b, s], ratio_occ[b, s], cover[b, s]))
    print("| **geometric mean** | | **%.3f** | **%.3f** | |" % (gmean(loo), gmean(loo_occ)))


if __name__ == "__main__":
    main()
