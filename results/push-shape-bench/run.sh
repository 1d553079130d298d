#!/usr/bin/env bash
# Push quick profile with all five fused kernels (as Pick's), 300 iterations per variant, timing only; rounds alternate order.
source /tmp/jobs/env.sh
cd /work/main
declare -A V=( [base]="" [b128]="--set sampler.batch_size=128" [m12]="--set model.dim_mults=[1,2]" [d24]="--set model.dim=24" [k3]="--set model.conv_kernel=3" )
for round in 1 2; do
  case $round in 1) order="base b128 m12 d24 k3";; *) order="k3 d24 m12 b128 base";; esac
  for v in $order; do
    rm -rf /tmp/kb-$v
    /usr/bin/time -f "%e %U %S" -o /tmp/kb-time /tmp/jobs/ssd-M train fetch-push --name kb --set model.gelu=fused --set critic.mish=fused --runs /tmp/kb-$v --set eval.at_end=false --set train.steps=300 --set train.checkpoint_every=100000 ${V[$v]} > /tmp/jobs/shape/$v-$round.log 2>&1
    echo "round $round $v: $(grep -o '300 new in [0-9.]* s, [0-9.]* it/s' /tmp/jobs/shape/$v-$round.log) wall user sys: $(cat /tmp/kb-time) params: $(grep -o '[0-9.]*M parameters\|parameters[^,]*' /tmp/jobs/shape/$v-$round.log | head -1)"
  done
done
