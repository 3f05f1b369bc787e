# lever: advice2_front (the shipped ga_rl_general) with Q starting in [-2, -1)
# GA + RL over the general mapper (protocol §2, issue 22): the paper's GA + RL in the training world, its
# states from the shipped `general` SOM (one map over the nearest echo on the right and the distance
# ahead, 220 states: the proof's controller's own perception, prior knowledge put into the features),
# with soft states, the shaped reward and a 40-minute convergence window (ours, protocol §2, §3 and §7),
# which together made it fail less in held-out rooms than GA + RL over the same mapper without them, and
# backing off a local problem the GA would give up (`ga.back_off`, ours, issue 30). The config for a
# controller meant for your own rooms: train it here, test it there (`torch-garl evaluate --run RUN
# --worlds DIR`). Measured: docs/evidence.md, "A shaped reward", "A longer convergence window" and
# "Corners: the levers" (where training in `training-acute` is measured too: better at acute corners,
# worse in the held-out suites, so not used here).
learner: ga_rl
seed: 0
som: general                 # the general mapper (protocol §2); the paper's is `default`
env:
  world: training
  profile: noisy
  front_shaping: 0.2        # lever (issue 30): a wall ahead nearer than 1.0 m costs
  front_clearance: 1.0
  reward_shaping: 0.2       # ours: inside the band the reward is -0.2 |d_right - 0.5 m| / 0.65 m, not 0 (tests keep the paper's r)
ttd:
  beta: 0.35
  lmbda: 0.8
  gamma: 0.95
  m: 30
  soft_sigma: 0.5
  q_low: -2.0
  q_high: -1.0           # ours: soft states, each update also moves the state map's nearest Kohonen neighbours
ga:
  population: 20            # 1 greedy + 6 random + 13 bred (paper §5.2)
  n_greedy: 1
  n_random: 6
  elite: 0                  # the fittest of the last generation carried over unchanged (ours; measured: docs/evidence.md)
  solve_steps: 100          # a chromosome that controls the robot 100 steps (30 s) solves the problem
  passes: 1                 # ... that many times running from the common start (ours; measured: docs/evidence.md)
  max_generations: 30
  patience: 5               # give up early when the best fitness stalls this many generations
  replay: 0                 # off-line replays of each generation's best chromosome through TTD (authors' ICINCO papers; measured, off: docs/evidence.md)
  open_steps: 40            # learnt states: only the states of the greedy run's last K moves stay open to the GA (ICINCO; 0 = all open; measured: docs/evidence.md)
  rank_bred: false          # the bred chromosomes run fittest parents first (ours; measured, off: docs/evidence.md)
  confirm: false            # a second greedy try from the restart pose before a GA starts (ours)
  back_off: 20              # ours: a problem the GA gives up is searched again from 20 steps further back on the path ...
  back_offs: 3              # ... up to 3 times (a turn that must begin before the restart pose; measured: docs/evidence.md)
convergence:
  window: 8000              # ours: 40 clean greedy minutes, not the paper's 10 (Q keeps learning the shaped reward on them; measured: docs/evidence.md)
  max_steps: 100000
logging:
  logger: csv
  log_every: 1000
  checkpoint_every: 10000
test:
  world: testing
  minutes: 10.0
advice:
  alphas: [1.7]
