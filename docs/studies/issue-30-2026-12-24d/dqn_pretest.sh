#!/bin/bash
# test each DQN run of d750 as soon as it has finished (the corners experiment then reuses the files)
P=/work/main/.venv/bin/torch-garl
for s in 753 754 755 756 757 758 759; do
  r=/work/study/d750/runs/trained/ga_rl_rooms-$s
  until [ -f $r/summary.json ] && ! grep -q '"stopped": true' $r/summary.json; do sleep 30; done
  for w in suiteA suiteB suiteC suiteD; do $P evaluate --run $r --worlds /work/study/$w --minutes 5 > /dev/null 2>&1; done
  $P evaluate --run $r --worlds /work/study/d750/worlds/corners --minutes 5 > /dev/null 2>&1
  $P evaluate --run $r --world testing --minutes 5 > /dev/null 2>&1
  echo "$s tested $(date)" >> /work/study/dqn_pretest.log
done
