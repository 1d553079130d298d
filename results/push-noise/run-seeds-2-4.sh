# Run on 2026-12-25 (afternoon): seeds 2-4 of the five-kernel grid, with run.sh's push_seed.
echo 19 > /proc/self/autogroup
source /tmp/jobs/env.sh
cd /work/main
SSD=/tmp/jobs/ssd
source <(sed -n '/^push_seed() {/,/^}/p' results/push-noise/run.sh)
push_seed 2
push_seed 3
push_seed 4
echo ALL_DONE $(date)
