#!/usr/bin/env bash
# Leave one dataset out over several draws of each dataset's test occlusions: one
# `[two_scale]` key's candidate values, each scored (`kerrain eval --methods adaptive`) on
# the six real splits and on the same data split again with seeds 1-3
# (scripts/split-spread.sh), 24 splits in all. For each dataset, the value with the best
# geometric mean of the MSE ratios over the other five datasets' 20 splits is scored on its
# own four. Ratios are against the best of TIN and IDW on each split
# (docs/results/real-<name>.json, out/split-seeds/<name>-<seed>/eval.json).
# Writes out/loo-draws/<key>/<value>/<name>-<draw>.json (kept: a rerun evaluates only what
# is missing) and prints Markdown tables. Needs ../shared/data, and the splits of
# scripts/real-splits.sh and scripts/split-spread.sh.
# Usage: scripts/loo-draws.sh KEY V...
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet
key=$1
shift
S=../shared/data
names=(lone-star autzen topography hexbin nebraska jacksboro)
official=($S/gh/lone_star_tls/split $S/gh/autzen_trim/split out/splits/topography out/splits/hexbin
  out/splits/nebraska out/splits/jacksboro)
for value in "$@"; do
  out=out/loo-draws/$key/$value
  mkdir -p "$out"
  printf '[two_scale]\n%s = %s\n' "$key" "$value" >"$out/model.toml"
  for k in "${!names[@]}"; do
    for draw in official 1 2 3; do
      dir=${official[$k]}
      [ "$draw" = official ] || dir=out/split-seeds/${names[$k]}-$draw
      [ -f "$out/${names[$k]}-$draw.json" ] && continue
      target/release/kerrain eval --train "$dir/train.xyz" --test "$dir/test.xyz" \
        --methods adaptive --config "$out/model.toml" --out "$out/${names[$k]}-$draw" >/dev/null
    done
  done
done
python3 - "$key" "$@" -- "${names[@]}" <<'PY'
import json, math, sys
args = sys.argv[1:]
key, values, names = args[0], args[1:args.index("--")], args[args.index("--") + 1:]
draws = ["official", "1", "2", "3"]

def methods(path):
    return {m["method"]: m for m in json.load(open(path))["methods"]}

def baseline(name, draw):
    path = "docs/results/real-%s.json" % name if draw == "official" else "out/split-seeds/%s-%s/eval.json" % (name, draw)
    m = methods(path)
    return [min(m[b][f] for b in ("tin", "idw")) for f in ("mse", "mse_occluded")]

ratio = {}
for v in values:
    for n in names:
        for d in draws:
            a = methods("out/loo-draws/%s/%s/%s-%s.json" % (key, v, n, d))["adaptive"]
            ratio[v, n, d] = [a[f] / b for f, b in zip(("mse", "mse_occluded"), baseline(n, d))]

def gm(xs):
    return math.exp(sum(math.log(x) for x in xs) / len(xs))

print("| %s | %s | geometric mean | splits above 1.0 |" % (key, " | ".join(names)))
print("|---|" + "---|" * (len(names) + 2))
for v in values:
    cells = ["%.3f / %.3f" % tuple(gm([ratio[v, n, d][i] for d in draws]) for i in (0, 1)) for n in names]
    alls = [ratio[v, n, d] for n in names for d in draws]
    print("| %s | %s | %.3f / %.3f | %d of %d |" % (v, " | ".join(cells), gm([r[0] for r in alls]),
          gm([r[1] for r in alls]), sum(r[0] > 1.0 for r in alls), len(alls)))
print()
print("Each dataset's cell: the geometric mean over its four draws (the official split and seeds 1-3),")
print("all test points / occluded ones.")
print()
print("| held-out dataset | value chosen on the other five | its four draws: ratio all / occluded | draws above 1.0 |")
print("|---|---|---|---|")
held = []
for n in names:
    others = [m for m in names if m != n]
    best = min(values, key=lambda v: gm([ratio[v, m, d][0] for m in others for d in draws]))
    rs = [ratio[best, n, d] for d in draws]
    held += rs
    print("| %s | %s | %s | %d |" % (n, best, ", ".join("%.3f / %.3f" % tuple(r) for r in rs), sum(r[0] > 1.0 for r in rs)))
print("| **geometric mean** | | **%.3f / %.3f** | %d of %d |" % (gm([r[0] for r in held]), gm([r[1] for r in held]),
      sum(r[0] > 1.0 for r in held), len(held)))
PY
