#!/usr/bin/env bash
# GoFAR on FetchPush, 300 updates: libm's tanh in the discriminator (ssd-j, the commit before) against the fused tanh (ssd-tanh); two rounds, alternating; the AM run beside it stopped with kill -STOP.
source /tmp/jobs/env.sh
cd /work/main
for r in 1 2; do for v in j tanh tanh j; do
  /usr/bin/time -f "$v %e wall %U user" /tmp/jobs/ssd-$v baseline gofar fetch-push --updates 300 --episodes 2 --out /tmp/jobs/tanhb/gofar-$v-$r.json 2>/tmp/jobs/tanhb/err-$v-$r.log | grep -o "updates in [0-9]* s.*success [0-9.]*"
  tail -1 /tmp/jobs/tanhb/err-$v-$r.log
done; done
