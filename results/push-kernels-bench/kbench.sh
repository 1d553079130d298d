#!/usr/bin/env bash
# Push quick profile (fused Mish, im2col, attention), 300 iterations; four variants, five rounds alternating.
source /tmp/jobs/env.sh
cd /work/main
B=/tmp/jobs/ssd-d
K="--set model.gelu=fused --set critic.mish=fused"
declare -A V=( [serial]="--set train.critic_ahead=false" [ahead]="" [serial-k]="--set train.critic_ahead=false $K" [ahead-k]="$K" )
for round in 1 2 3 4 5; do
  case $round in 1|3|5) order="serial ahead serial-k ahead-k";; *) order="ahead-k serial-k ahead serial";; esac
  for v in $order; do
    rm -rf /tmp/kb
    /usr/bin/time -f "%e %U %S" -o /tmp/kb-time $B train fetch-push --name kb --runs /tmp/kb ${V[$v]} --set eval.at_end=false --set train.steps=300 --set train.checkpoint_every=100000 > /tmp/kb2-$v-$round.log 2>&1
    echo "round $round $v: $(grep -o '300 new in [0-9.]* s, [0-9.]* it/s' /tmp/kb2-$v-$round.log) cpu(wall user sys): $(cat /tmp/kb-time) last: $(grep -o '"diffusion_loss":[0-9.]*,"critic_loss":[0-9.]*' /tmp/kb2-$v-$round.log | tail -1)"
  done
done
