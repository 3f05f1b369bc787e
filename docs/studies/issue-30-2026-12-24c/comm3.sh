#!/bin/bash
# committees of 3 consecutive seeds of ga_rl_rooms 750-779 (ten), suites A-D and the testing world
P=/work/main/.venv/bin/torch-garl
while ! grep -q "^all" /work/study/t750_comm/study.log 2>/dev/null; do sleep 20; done
mkdir -p /work/study/comm3; cd /work/study/comm3
T=/work/study/s750/runs/trained/ga_rl_rooms
for i in $(seq 0 9); do
  runs=""; for k in 0 1 2; do runs="$runs $T-$((750 + 3*i + k))"; done
  $P committee --runs $runs --out c$i --overwrite >> study.log 2>&1
done
for i in $(seq 0 9); do
  for s in suiteA suiteB suiteC suiteD; do $P evaluate --run c$i --worlds /work/study/$s --minutes 5 > /dev/null 2>&1; done
  $P evaluate --run c$i --world testing --minutes 5 > /dev/null 2>&1
  echo "c$i tested $(date)" >> study.log
done
echo all $(date) >> study.log
