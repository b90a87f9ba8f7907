#!/usr/bin/env python3
"""Summary table of `kerrain eval` JSON files: the default model (`adaptive`) against the best
of TIN, IDW and the stationary GP per split, at all and at occluded test points.

    python3 scripts/real-summary.py DIR NAME...     (reads DIR/real-NAME.json)
    python3 scripts/real-summary.py --calibration DIR BEFORE_DIR NAME...
        (coverage of BEFORE_DIR/uncalibrated-NAME.json next to DIR/real-NAME.json)
"""
import json
import math
import sys

BASELINES = ("tin", "idw", "standard")


def calibration(folder, before_folder, names):
    print("| split | cover 1σ before | cover 2σ before | NLPD before | cover 1σ after | cover 2σ after | NLPD after |")
    print("|---|---|---|---|---|---|---|")
    for name in names:
        rows = []
        for path in ("%s/uncalibrated-%s.json" % (before_folder, name), "%s/real-%s.json" % (folder, name)):
            with open(path) as f:
                rows.append([r for r in json.load(f)["methods"] if r["method"] == "adaptive"][0])
        print("| %s | %.3f | %.3f | %.3f | %.3f | %.3f | %.3f |" % (
            name, rows[0]["cover1"], rows[0]["cover2"], rows[0]["nlpd"], rows[1]["cover1"], rows[1]["cover2"],
            rows[1]["nlpd"]))


def main():
    if sys.argv[1] == "--calibration":
        calibration(sys.argv[2], sys.argv[3], sys.argv[4:])
        return
    folder, names = sys.argv[1], sys.argv[2:]
    print("| split | adaptive MSE | best baseline | ratio | adaptive MSE occluded | best baseline occluded | ratio | cover 2σ |")
    print("|---|---|---|---|---|---|---|---|")
    logs, logs_occ, covers = [], [], []
    for name in names:
        with open("%s/real-%s.json" % (folder, name)) as f:
            rows = {r["method"]: r for r in json.load(f)["methods"]}
        ours = rows["adaptive"]
        best = min(BASELINES, key=lambda m: rows[m]["mse"])
        best_occ = min(BASELINES, key=lambda m: rows[m]["mse_occluded"])
        ratio = ours["mse"] / rows[best]["mse"]
        ratio_occ = ours["mse_occluded"] / rows[best_occ]["mse_occluded"]
        logs.append(math.log(ratio))
        logs_occ.append(math.log(ratio_occ))
        covers.append(ours["cover2"])
        print("| %s | %.5g | %s %.5g | %.3f | %.5g | %s %.5g | %.3f | %.3f |" % (
            name, ours["mse"], best, rows[best]["mse"], ratio, ours["mse_occluded"], best_occ,
            rows[best_occ]["mse_occluded"], ratio_occ, ours["cover2"]))
    gm = math.exp(sum(logs) / len(logs))
    gm_occ = math.exp(sum(logs_occ) / len(logs_occ))
    print("| **geometric mean / mean** | | | **%.3f** | | | **%.3f** | **%.3f** |" % (
        gm, gm_occ, sum(covers) / len(covers)))


if __name__ == "__main__":
    main()
