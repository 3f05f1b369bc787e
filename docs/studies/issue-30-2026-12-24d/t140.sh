#!/bin/bash
cd /work/study
P=/work/main/.venv/bin/torch-garl
$P experiment corners --configs ga_rl_committee --seeds 2 --first-seed 140 --workers 1 --suites /work/study/suiteA /work/study/suiteB /work/study/suiteC /work/study/suiteD --out /work/study/t140 learner=ttd > t140.log 2>&1
echo "done $(date)" >> t140.log
