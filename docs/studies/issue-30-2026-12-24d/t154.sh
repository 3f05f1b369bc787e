#!/bin/bash
cd /work/study
P=/work/main/.venv/bin/torch-garl
$P experiment corners --configs ga_rl_committee --seeds 2 --first-seed 154 --workers 1 --suites /work/study/suiteA /work/study/suiteB /work/study/suiteC /work/study/suiteD --out /work/study/t154 learner=ttd > t154.log 2>&1
echo "done $(date)" >> t154.log
