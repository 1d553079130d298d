# Run on 2026-12-25 beside seed 3's training: training seed 2's best of 8 on the selection seeds, and the critic swap.
echo 19 > /proc/self/autogroup
source /tmp/jobs/env.sh
cd /work/main
SSD=/tmp/jobs/ssd
R=runs/five-kernels/fetch-push
O=results/push-noise
for S in 100 101; do
  f=$O/train2-eval$S-k8-noise0.5.json
  [ -f $f ] || $SSD eval $R/quick-seed2 --seed $S --episodes 100 --set eval.plan_candidates=8 --set eval.noise_scale=0.5 --out $f
done
# critic swap on the own seeds (50 episodes, K = 8, noise 0.5)
f=$O/train2-own-k8-critic0.json
[ -f $f ] || $SSD eval $R/quick-seed2 --seed 2 --episodes 50 --set eval.plan_candidates=8 --set eval.noise_scale=0.5 --set eval.critic_heads=$R/quick-seed0/checkpoints/step-00040000/critic.bpk --out $f
f=$O/train0-own-k8-critic2.json
[ -f $f ] || $SSD eval $R/quick-seed0 --seed 0 --episodes 50 --set eval.plan_candidates=8 --set eval.noise_scale=0.5 --set eval.critic_heads=$R/quick-seed2/checkpoints/step-00040000/critic.bpk --out $f
echo DIAG_DONE $(date)
