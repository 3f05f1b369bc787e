#!/bin/bash
cd /work/study
P=/work/main/.venv/bin/torch-garl
$P experiment corners --configs ga_rl_rooms --seeds 10 --first-seed 750 --angles 60 --workers 2 --suites /work/study/suiteA /work/study/suiteB /work/study/suiteC /work/study/suiteD --out /work/study/d750 learner=dqn > d750.log 2>&1
echo "done $(date)" >> d750.log
