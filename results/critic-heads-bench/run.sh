#!/bin/bash
# Push's quick profile (all five fused kernels), 400 iterations, the binary before (ssd-B, c93b001)
# and with the critic's heads at once (ssd-heads), alternating; the grid's job stopped meanwhile.
for r in 1 2 3; do for b in B heads; do
  rm -rf /tmp/prof
  /tmp/jobs/ssd-$b train fetch-push --runs /tmp/prof --name p --set train.steps=400 \
    --set model.gelu=fused --set critic.mish=fused --set eval.at_end=false \
    --set train.checkpoint_every=100000 2>&1 | grep -o "400 new in.*" | cut -c1-120 | sed "s/^/round $r $b: /"
done; done
