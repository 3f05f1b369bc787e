#!/bin/bash
# committees of 5 seeds of the shipped config (700-749), each tested in suites A-D, the kites and the testing world
cd /work/study/committee
P="env PYTHONPATH=/work/main /work/main/.venv/bin/python -m torch_garl.cli"
while ! grep -q done train.log 2>/dev/null; do sleep 20; done
test_one() {
  c=$1
  for s in suiteA suiteB suiteC suiteD; do $P evaluate --run comm/$c --worlds /work/study/$s --minutes 5 > /dev/null 2>&1; done
  $P evaluate --run comm/$c --worlds /work/study/val_cand/worlds/corners --minutes 5 > /dev/null 2>&1
  $P evaluate --run comm/$c --world testing --minutes 5 > /dev/null 2>&1
  echo "$c tested" >> study.log
}
mkdir -p comm
for i in 0 1 2 3 4 5 6 7 8 9; do
  runs=""; for k in 0 1 2 3 4; do runs="$runs runs/advice2_front-$((700 + 5*i + k))"; done
  $P committee --runs $runs --out comm/c$i --overwrite >> study.log 2>&1
done
for i in 0 2 4 6 8; do test_one c$i & test_one c$((i+1)); wait; done
echo all >> study.log
