#!/usr/bin/env bash
# The fused attention's softmax by blocks of 8 rows against the row-by-row softmax: Pick quick profile, 300 training iterations and an 8-episode evaluation of training seed 0 (K = 8 every step); rounds alternating.
source /tmp/jobs/env.sh
cd /work/main
declare -A B=( [rows]=/tmp/jobs/ssd-pool [blocks]=/tmp/jobs/ssd-attn )  # ssd binaries: the commit before, and this change
for round in 1 2 3; do
  case $round in 1|3) order="rows blocks";; *) order="blocks rows";; esac
  for v in $order; do
    rm -rf /tmp/kb-$v
    /usr/bin/time -f "%e %U %S" -o /tmp/kb-time ${B[$v]} train fetch-pick-and-place --name kb --runs /tmp/kb-$v --set eval.at_end=false --set train.steps=300 --set train.checkpoint_every=100000 > /tmp/jobs/attnb/$v-$round.log 2>&1
    echo "round $round $v train: $(grep -o '300 new in [0-9.]* s, [0-9.]* it/s' /tmp/jobs/attnb/$v-$round.log) cpu(wall user sys): $(cat /tmp/kb-time) last: $(grep -o '"critic_loss":[0-9.]*,"critic_penalty":[0-9.]*,"diffusion_loss":[0-9.]*' /tmp/kb-$v/fetch-pick-and-place/kb/metrics.jsonl | tail -1)"
    /usr/bin/time -f "%e %U %S" -o /tmp/kb-time ${B[$v]} eval runs/fetch-pick-and-place/quick-seed0 --seed 100 --episodes 8 --out /tmp/jobs/attnb/eval-$v-$round.json > /tmp/jobs/attnb/eval-$v-$round.log 2>&1
    echo "round $round $v eval: cpu(wall user sys): $(cat /tmp/kb-time) $(grep -o 'success [0-9.]* ± [0-9.]*' /tmp/jobs/attnb/eval-$v-$round.log | head -1)"
  done
done
