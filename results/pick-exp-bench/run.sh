#!/usr/bin/env bash
# Pick quick profile (all five fused kernels), 300 iterations: HEAD's binary (libm expf) against the vectorizable exp; rounds alternating.
source /tmp/jobs/env.sh
cd /work/main
declare -A B=( [libm]=/tmp/jobs/ssd-g [vexp]=/tmp/jobs/ssd-exp )  # ssd binaries: the commit before, and the one with the exponential
for round in 1 2 3 4; do
  case $round in 1|3) order="libm vexp";; *) order="vexp libm";; esac
  for v in $order; do
    rm -rf /tmp/kb-$v
    /usr/bin/time -f "%e %U %S" -o /tmp/kb-time ${B[$v]} train fetch-pick-and-place --name kb --runs /tmp/kb-$v --set eval.at_end=false --set train.steps=300 --set train.checkpoint_every=100000 > /tmp/jobs/expb/$v-$round.log 2>&1
    echo "round $round $v: $(grep -o '300 new in [0-9.]* s, [0-9.]* it/s' /tmp/jobs/expb/$v-$round.log) cpu(wall user sys): $(cat /tmp/kb-time) last: $(grep -o '"critic_loss":[0-9.]*,"critic_penalty":[0-9.]*,"diffusion_loss":[0-9.]*' /tmp/kb-$v/fetch-pick-and-place/kb/metrics.jsonl | tail -1)"
  done
done
