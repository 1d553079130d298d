#!/usr/bin/env bash
# Issue 18, Push's time bar: after the Slide grid's seed 3, stop the grid (seed 4 resumes next
# session) and train Push's profile with all five fused kernels at horizon 15 (training seed 0), alone;
# then evaluate it on the selection seeds 100 / 101 (v 0.7, a new plan every step, K = 8 and K = 1).
source /tmp/jobs/env.sh
cd /work/main
while [ ! -f runs/fetch-slide/quick-seed3/reproduce.json ]; do sleep 20; done
sleep 5
pkill -9 -f "bash /tmp/jobs/slide/run.sh"; pkill -9 -f "ssd-S reproduce-tables"; sleep 2; pkill -9 -f "ssd-S reproduce-tables"
echo "grid stopped $(date -u +%T)"
echo 19 > /proc/self/autogroup
/tmp/jobs/ssd-S train fetch-push --runs runs/h15 --name seed0 --set sampler.seed=0 --set train.seed=0 \
  --set model.gelu=fused --set critic.mish=fused --set sampler.horizon=15 --set eval.at_end=false
echo "trained $(date -u +%T)"
for s in 100 101; do
  for k in 8 1; do
    /tmp/jobs/ssd-S eval runs/h15/fetch-push/seed0 --seed $s --target-v 0.7 --replan-every 1 \
      --set eval.plan_candidates=$k --out results/push-horizon-15/s0-v0.7-k$k-r1-seed$s.json
  done
done
echo "done $(date -u +%T)"
