#!/usr/bin/env bash
# Issue 21: the compare suite with all five fused kernels, three rounds, nothing else running.
source /tmp/jobs/env.sh
cd /work/main
for r in 1 2 3; do
  echo "round $r start $(date -u +%T)"
  /tmp/jobs/ssd-bench-M --suite compare --presets small --plan-batches 1,64 --ssd-profiles quick --eval-episodes 16 --data-parallel 2 --mish fused --im2col fused --attention fused --gelu fused --critic-mish fused --python .tools/bench-venv/bin/python --out results/kernels-compare/all5-r$r
  echo "round $r end $(date -u +%T)"
done
