#!/usr/bin/env bash
# Pick quick profile, 300 iterations: per-step slice pools (HEAD) against process-wide pools; rounds alternating.
source /tmp/jobs/env.sh
cd /work/main
declare -A B=( [fresh]=/tmp/jobs/ssd-i [kept]=/tmp/jobs/ssd-pool )  # ssd binaries: HEAD before this change (pools per call) and with it
for round in 1 2 3 4; do
  case $round in 1|3) order="fresh kept";; *) order="kept fresh";; esac
  for v in $order; do
    rm -rf /tmp/kb-$v
    /usr/bin/time -f "%e %U %S" -o /tmp/kb-time ${B[$v]} train fetch-pick-and-place --name kb --runs /tmp/kb-$v --set eval.at_end=false --set train.steps=300 --set train.checkpoint_every=100000 > /tmp/jobs/poolb/$v-$round.log 2>&1
    echo "round $round $v: $(grep -o '300 new in [0-9.]* s, [0-9.]* it/s' /tmp/jobs/poolb/$v-$round.log) cpu(wall user sys): $(cat /tmp/kb-time) last: $(grep -o '"critic_loss":[0-9.]*,"critic_penalty":[0-9.]*,"diffusion_loss":[0-9.]*' /tmp/kb-$v/fetch-pick-and-place/kb/metrics.jsonl | tail -1)"
  done
done
