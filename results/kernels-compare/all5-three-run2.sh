#!/usr/bin/env bash
# Issue 21: three more rounds, alternating all five fused kernels and the three before them.
source /tmp/jobs/env.sh
cd /work/main
B="/tmp/jobs/ssd-bench-M --suite compare --presets small --plan-batches 1,64 --ssd-profiles quick --eval-episodes 16 --data-parallel 2 --mish fused --im2col fused --attention fused --python .tools/bench-venv/bin/python"
for r in 4 5 6; do
  echo "round $r start $(date -u +%T)"
  $B --gelu fused --critic-mish fused --out results/kernels-compare/all5-r$r
  $B --out results/kernels-compare/three-r$r
  echo "round $r end $(date -u +%T)"
done
