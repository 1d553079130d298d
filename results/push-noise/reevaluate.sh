# Run on 2026-12-25 after run-seeds-2-4.sh: the grid's records at noise 0.2 kept in grid-noise0.2/, then the grid evaluated again at the profile's noise.
echo 19 > /proc/self/autogroup
source /tmp/jobs/env.sh
cd /work/main
mkdir -p results/push-noise/grid-noise0.2
cp results/quick-five-kernels/tables.md results/quick-five-kernels/summary.md results/quick-five-kernels/observations.json results/push-noise/grid-noise0.2/
for n in 0 1 2 3 4; do cp results/quick-five-kernels/runs/fetch-push/quick-seed$n/reproduce.json results/push-noise/grid-noise0.2/seed$n-reproduce.json; done
echo "reeval start $(date)"
/tmp/jobs/ssd reproduce-tables --profile quick --envs fetch-push --seeds 5 --no-sweep \
  --set model.gelu=fused --set critic.mish=fused \
  --runs runs/five-kernels --configs configs --results results/quick-five-kernels
echo "REEVAL_DONE $(date)"
