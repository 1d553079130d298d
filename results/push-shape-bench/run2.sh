#!/usr/bin/env bash
# Push quick profile with all five fused kernels, 300 iterations: two stages at wider widths.
source /tmp/jobs/env.sh
cd /work/main
declare -A V=( [base]="" [m12d48]="--set model.dim_mults=[1,2] --set model.dim=48" [m12d64]="--set model.dim_mults=[1,2] --set model.dim=64" [m14]="--set model.dim_mults=[1,4]" )
for round in 1 2; do
  case $round in 1) order="base m12d48 m12d64 m14";; *) order="m14 m12d64 m12d48 base";; esac
  for v in $order; do
    rm -rf /tmp/kb-$v
    /usr/bin/time -f "%e %U %S" -o /tmp/kb-time /tmp/jobs/ssd-M train fetch-push --name kb --set model.gelu=fused --set critic.mish=fused --runs /tmp/kb-$v --set eval.at_end=false --set train.steps=300 --set train.checkpoint_every=100000 ${V[$v]} > /tmp/jobs/shape/$v-$round.log 2>&1
    echo "round $round $v: $(grep -o '300 new in [0-9.]* s, [0-9.]* it/s' /tmp/jobs/shape/$v-$round.log) wall user sys: $(cat /tmp/kb-time)"
  done
done
