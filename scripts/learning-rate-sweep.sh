#!/bin/bash
# Learning-rate sweep on the paper's artificial terrain: BL gain over standard.
cd "$(dirname "$0")/.."
out=docs/results/learning-rate.md
{
echo "# Learning-rate parameters (slope, offset) on the paper's artificial terrain"
echo
echo "Gain of bounded-linear over the stationary GP (1 - MSE/MSE_standard, all cells, mean of 4 seeds),"
echo "made by \`scripts/learning-rate-sweep.sh\` (one \`kerrain experiment paper-fig3 --seeds 4 --removed 0,0.15"
echo "--methods standard,bounded-linear\` per setting, with \`configs/paper-synthetic.toml\` plus the learning rate)."
echo "The default is the row marked \*."
echo
echo "| slope | offset | removed | 0.05 | 0.1 | 0.2 | 0.3 | 0.4 | 0.5 |"
echo "|---|---|---|---|---|---|---|---|---|"
} > $out
for so in "5 0.2" "5 0.5" "5 0.75" "5 1.0" "10 1.0" "3 1.0" "2 1.0" "3 1.5" "2 1.5"; do
  set -- $so
  printf "[adaptation]\nsigma_min = 0.001\nsigma_max = 5.0\nlearning_rate = { slope = $1, offset = $2 }\n" > /tmp/lr.toml
  ./target/release/kerrain experiment paper-fig3 --seeds 4 --removed 0,0.15 --methods standard,bounded-linear --out-dir /tmp/lr_out --config /tmp/lr.toml 2>/dev/null
  mark=""; [ "$1 $2" = "2 1.5" ] && mark="\*"
  for r in 0 15; do
    row=$(sed -n "/Gain/,\$p" /tmp/lr_out/paper-fig3.md | awk -v h="### $r % removed" '$0==h{on=1;next} /^###/{on=0} on && /^\| 0/' | awk -F'|' '{printf " %s |", $3}')
    echo "| $1$mark | $2 | $r % |$row" >> $out
  done
done
