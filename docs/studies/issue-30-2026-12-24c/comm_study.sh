#!/bin/bash
# usage: comm_study.sh STUDY LABEL OUT : committees of 750-754 and 755-759 of STUDY/runs/trained/LABEL-SEED,
# each tested in suites A-D, the ten kites and the testing world (5 min per start pose)
STUDY=$1; LABEL=$2; OUT=$3
P=/work/main/.venv/bin/torch-garl
while [ ! -f /work/study/$STUDY/corners.json ]; do sleep 20; done
mkdir -p /work/study/$OUT; cd /work/study/$OUT
T=/work/study/$STUDY/runs/trained/$LABEL
for i in 0 1; do
  runs=""; for k in 0 1 2 3 4; do runs="$runs $T-$((750 + 5*i + k))"; done
  $P committee --runs $runs --out c$i --overwrite >> study.log 2>&1
done
test_one() {
  c=$1
  for s in suiteA suiteB suiteC suiteD; do $P evaluate --run $c --worlds /work/study/$s --minutes 5 > /dev/null 2>&1; done
  $P evaluate --run $c --worlds /work/study/gc700/worlds/corners --minutes 5 > /dev/null 2>&1
  $P evaluate --run $c --world testing --minutes 5 > /dev/null 2>&1
  echo "$c tested $(date)" >> study.log
}
test_one c0; test_one c1
echo all $(date) >> study.log
