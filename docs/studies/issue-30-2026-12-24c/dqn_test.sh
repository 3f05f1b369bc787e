#!/bin/bash
P=/work/main/.venv/bin/torch-garl
for s in "$@"; do
  r=/work/study/d750/runs/trained/ga_rl_rooms-$s
  for w in suiteA suiteB suiteC suiteD; do $P evaluate --run $r --worlds /work/study/$w --minutes 5 > /dev/null 2>&1; done
  $P evaluate --run $r --world testing --minutes 5 > /dev/null 2>&1
  echo "$s tested $(date)" >> /work/study/dqn_test.log
done
