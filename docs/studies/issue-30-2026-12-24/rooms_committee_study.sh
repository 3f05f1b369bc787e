#!/bin/bash
# committees of 5 runs of the training-set config (seeds 600-609 and 700-709), tested in suites A-D, the kites and the testing world
cd /work/study/rooms_comm
P="env PYTHONPATH=/work/main /work/main/.venv/bin/python -m torch_garl.cli"
while [ ! -f /work/study/trainset_val/corners.json ]; do sleep 15; done
mkdir -p comm
T1=/work/study/trainset_lev/runs/trained/trainset; T2=/work/study/trainset_val/runs/trained/trainset
$P committee --runs $T1-600 $T1-601 $T1-602 $T1-603 $T1-604 --out comm/r0 --overwrite >> study.log 2>&1
$P committee --runs $T1-605 $T1-606 $T1-607 $T1-608 $T1-609 --out comm/r1 --overwrite >> study.log 2>&1
$P committee --runs $T2-700 $T2-701 $T2-702 $T2-703 $T2-704 --out comm/r2 --overwrite >> study.log 2>&1
$P committee --runs $T2-705 $T2-706 $T2-707 $T2-708 $T2-709 --out comm/r3 --overwrite >> study.log 2>&1
test_one() {
  c=$1
  for s in suiteA suiteB suiteC suiteD; do $P evaluate --run comm/$c --worlds /work/study/$s --minutes 5 > /dev/null 2>&1; done
  $P evaluate --run comm/$c --world testing --minutes 5 > /dev/null 2>&1
  echo "$c tested" >> study.log
}
test_one r0 & test_one r1; wait
test_one r2 & test_one r3; wait
echo all >> study.log
