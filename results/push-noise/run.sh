# Run on 2026-12-25 (morning): stopped after "extras push seed 1 done" by run-k8-selection.sh (the Pick data and push_seed 2 never ran here); seeds 2-4 ran in the afternoon, run-seeds-2-4.sh.
echo 19 > /proc/self/autogroup
source /tmp/jobs/env.sh
cd /work/main
SSD=/tmp/jobs/ssd
mkdir -p results/push-noise results/pick-noise
[ -f data/fetch-push.hdf5 ] || { echo "gen push $(date)"; $SSD gen-data fetch-push --threads 2; }
push_seed() {
  n=$1; seeds="$(seq -s, 0 $n),"
  echo "grid push seed $n start $(date)"
  $SSD reproduce-tables --profile quick --envs fetch-push --seeds $seeds --no-sweep \
    --set model.gelu=fused --set critic.mish=fused --set eval.noise_scale=0.2 \
    --runs runs/five-kernels --configs configs --results results/quick-five-kernels
  echo "grid push seed $n done $(date)"
  R=runs/five-kernels/fetch-push/quick-seed$n
  for S in 100 101; do for NS in 0.5 0.2; do
    f=results/push-noise/train$n-eval$S-k1-noise$NS.json
    [ -f $f ] || $SSD eval $R --seed $S --episodes 100 --set eval.plan_candidates=1 --set eval.noise_scale=$NS --out $f
  done; done
  for K in 1 8; do
    f=results/push-noise/train$n-own-k$K-noise0.5.json
    [ -f $f ] || $SSD eval $R --seed $n --episodes 50 --set eval.plan_candidates=$K --set eval.noise_scale=0.5 --out $f
  done
  echo "extras push seed $n done $(date)"
}
push_seed 0
push_seed 1
[ -f data/fetch-pick-and-place.hdf5 ] || { echo "gen pick $(date)"; $SSD gen-data fetch-pick-and-place --threads 2; }
push_seed 2
echo ALL_DONE $(date)
