#!/bin/bash
# Waits for the quick grid's maze2d-large step (PID given), then: FetchPush with two Unet stages
# (model.dim_mults = [1, 2]) and all five fused kernels, training seeds 0 and 1, each alone;
# evaluated on the selection seeds 100 and 101 (K = 8 and K = 1, every step, v = 0.7);
# then the grid's FetchSlide seeds.
echo 19 > /proc/self/autogroup
source /tmp/jobs/env.sh
cd /work/main
while kill -0 $1 2>/dev/null; do sleep 20; done
date
R=results/push-two-stages
for k in 0 1; do
  /tmp/jobs/ssd-M train fetch-push --runs runs/m12 --name seed$k --set sampler.seed=$k --set train.seed=$k \
    --set 'model.dim_mults=[1,2]' --set model.gelu=fused --set critic.mish=fused --set eval.at_end=false \
    > /tmp/jobs/m12/train-s$k.log 2>&1
  date; grep -o 'train: 40000/40000.*\|[0-9]* new in [0-9.]* s, [0-9.]* it/s' /tmp/jobs/m12/train-s$k.log | tail -2
  for s in 100 101; do
    for K in 8 1; do
      /tmp/jobs/ssd-M eval runs/m12/fetch-push/seed$k --seed $s --target-v 0.7 --replan-every 1 \
        --set eval.plan_candidates=$K --out $R/s$k-v0.7-k$K-r1-seed$s.json > /tmp/jobs/m12/eval-s$k-k$K-$s.log 2>&1
      echo "seed $k K=$K @$s: $(python3 -c "import json;r=json.load(open('$R/s$k-v0.7-k$K-r1-seed$s.json'))[0];print(r['success'],r['seconds'])")"
    done
  done
done
date
/tmp/jobs/ssd-M reproduce-tables --profile quick --envs fetch-slide --seeds 0,1,2,3,4 --no-sweep --runs runs --configs configs --results /tmp/jobs/slide-results
date
