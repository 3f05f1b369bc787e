#!/bin/bash
# (the study machine's paths: /work/study; the kites are the ten of `experiment corners --angles 45:90:5`)
# committees of 5 consecutive seeds of ga_rl_rooms (750-779), each tested in suites A-D, the ten kites and the testing world
cd /work/study/rooms_comm
P=/work/main/.venv/bin/torch-garl
while [ ! -f /work/study/s750/corners.json ]; do sleep 15; done
T=/work/study/s750/runs/trained/ga_rl_rooms
mkdir -p comm
for i in 0 1 2 3 4 5; do
  runs=""; for k in 0 1 2 3 4; do runs="$runs $T-$((750 + 5*i + k))"; done
  $P committee --runs $runs --out comm/c$i --overwrite >> study.log 2>&1
done
test_one() {
  c=$1
  for s in suiteA suiteB suiteC suiteD; do $P evaluate --run comm/$c --worlds /work/study/$s --minutes 5 > /dev/null 2>&1; done
  $P evaluate --run comm/$c --worlds /work/study/gc700/worlds/corners --minutes 5 > /dev/null 2>&1
  $P evaluate --run comm/$c --world testing --minutes 5 > /dev/null 2>&1
  echo "$c tested $(date)" >> study.log
}
test_one c0 & test_one c1; wait
test_one c2 & test_one c3; wait
test_one c4 & test_one c5; wait
echo all >> study.log
