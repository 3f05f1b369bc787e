#!/bin/bash
cd /work/study
P=/work/main/.venv/bin/torch-garl
$P experiment corners --configs ga_rl_committee --seeds 2 --first-seed 152 --workers 1 --suites /work/study/suiteA /work/study/suiteB /work/study/suiteC /work/study/suiteD --out /work/study/t152 learner=ttd > t152.log 2>&1
echo "done $(date)" >> t152.log
