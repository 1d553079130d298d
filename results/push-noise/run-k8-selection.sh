echo 19 > /proc/self/autogroup
source /tmp/jobs/env.sh
cd /work/main
SSD=/tmp/jobs/ssd
until grep -q "extras push seed 1 done" /tmp/jobs/main.log; do sleep 20; done
pkill -f /tmp/jobs/main.sh; sleep 2; pkill -f "ssd gen-data fetch-pick"; pkill -f "reproduce-tables"
echo "main stopped $(date)"
for n in 0 1; do for S in 100 101; do for NS in 0.5 0.2; do
  f=results/push-noise/train$n-eval$S-k8-noise$NS.json
  [ -f $f ] || $SSD eval runs/five-kernels/fetch-push/quick-seed$n --seed $S --episodes 100 --set eval.plan_candidates=8 --set eval.noise_scale=$NS --out $f
done; done; done
echo "k8 selection done $(date)"
[ -f data/maze2d-umaze.hdf5 ] || { echo "gen umaze $(date)"; $SSD gen-data maze2d-umaze; }
for K in 3 4; do
  echo "iql task seed $K $(date)"
  $SSD baseline iql maze2d-umaze --goals task --seed $K --out results/baselines-iql-task/seed$K.json
done
echo AFTER_DONE $(date)
