#!/usr/bin/env bash
# The accuracy cost of tapering: untapered dense vs tapered sparse, for several taper
# factors c (R = c * sigma_max), on the paper's artificial terrain (noise 0.3, 15 %
# removed, 5 seeds) and on a real crop (the lone-star split's train/test points inside
# a 6 m x 6 m box). Writes docs/results/taper.md. Needs numpy and ../shared/data.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release --quiet
k=target/release/kerrain
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT
split=../shared/data/gh/lone_star_tls/split
python3 scripts/points.py crop "$split" 515378.6 4918348.4 6 "$tmp/crop_"
mse() { python3 scripts/points.py mse "$1" "$2"; }
for s in 1 2 3 4 5; do $k synth paper --noise 0.3 --removed 0.15 --seed $s --out "$tmp/paper$s" >/dev/null; done
{
  echo "# Accuracy cost of tapering"
  echo
  echo "Made by \`scripts/taper-table.sh\`. R = c * sigma_max (Wendland phi_3,1 taper). 'none' is the dense,"
  echo "untapered model; the others run \`--solver sparse\` with \`solver.taper_factor = c\`."
  echo "Paper terrain: MSE against the truth at all 441 cells, mean of 5 seeds (noise 0.3, 15 % removed,"
  echo "\`configs/paper-synthetic.toml\` bounds). Real crop: lone-star split, train/test points in a 6 m square"
  echo "at (515378.6, 4918348.4), MSE at the test points, default bounds. nnz/row: stored lower-triangle"
  echo "entries of K per training point (2x-1 for the full matrix), from the predict header."
  echo
  echo "| c | method | paper MSE | paper nnz/row | crop MSE | crop nnz/row |"
  echo "|---|---|---|---|---|---|"
} > "$tmp/table.md"
for c in none 1.5 2 3 4; do
  for m in standard bounded-linear; do
    if [ "$c" = none ]; then
      printf '[adaptation]\nsigma_min = 0.001\nsigma_max = 5.0\n[solver]\nkind = "dense"\n' > "$tmp/p.toml"
      printf '[solver]\nkind = "dense"\n' > "$tmp/c.toml"
    else
      printf '[adaptation]\nsigma_min = 0.001\nsigma_max = 5.0\n[solver]\nkind = "sparse"\ntaper_factor = %s\n' "$c" > "$tmp/p.toml"
      printf '[solver]\nkind = "sparse"\ntaper_factor = %s\n' "$c" > "$tmp/c.toml"
    fi
    tot=0; nnzp=""
    for s in 1 2 3 4 5; do
      $k predict --train "$tmp/paper$s/train.xyz" --at "$tmp/paper$s/grid.xyz" --out "$tmp/o" --method $m --config "$tmp/p.toml"
      tot=$(python3 -c "print($tot + $(mse "$tmp/o" "$tmp/paper$s/grid.xyz"))")
      nnzp=$(grep -o 'nnz/row [0-9.]*' "$tmp/o" | awk '{print $2}' || true)
    done
    $k predict --train "$tmp/crop_train.xyz" --at "$tmp/crop_test.xyz" --out "$tmp/o" --method $m --config "$tmp/c.toml"
    nnzc=$(grep -o 'nnz/row [0-9.]*' "$tmp/o" | awk '{print $2}' || true)
    echo "| $c | $m | $(python3 -c "print('%.4f' % ($tot / 5))") | ${nnzp:-dense} | $(mse "$tmp/o" "$tmp/crop_test.xyz") | ${nnzc:-dense} |" >> "$tmp/table.md"
  done
done
mkdir -p docs/results
cp "$tmp/table.md" docs/results/taper.md
cat docs/results/taper.md
