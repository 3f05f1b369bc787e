# GA + RL learning in the room it will work in (issue 30): `ga_rl_general.yaml` with the paper's
# 10-minute convergence window (2000 steps, paper §5) instead of its 40 minutes, Q starting in [-2, -1)
# instead of [-1, 0), and 2000 confirming steps. The longer window makes a table learnt in the training
# world general enough for rooms it never saw; a robot learning in place is tested by the room itself,
# and with 40 minutes most runs do not converge within 120 simulated minutes. With Q from [-1, 0) the
# greedy run drifts to untried actions while it learns on, and a converged table often failed in its own
# room (26-44 times per 10 min); the lower start and the confirming steps (the table held at the window's
# end must run 2000 more clean steps itself, and it is the one exported) left converged tables almost
# clean there, with as many runs converging (docs/evidence.md, "The table a converged run exports").
# Name your room: `torch-garl train --config ga_rl_in_place env.world=ROOM.yaml test.world=ROOM.yaml
# --out runs/mine`. For rooms the robot has not seen, use `ga_rl_rooms.yaml` (a training set) instead.
# Everything else is `ga_rl_general.yaml`'s.
learner: ga_rl
seed: 0
som: general                 # the general mapper (protocol §2); the paper's is `default`
env:
  world: training           # set your room: env.world=ROOM.yaml test.world=ROOM.yaml
  profile: noisy
  reward_shaping: 0.2       # ours: inside the band the reward is -0.2 |d_right - 0.5 m| / 0.65 m, not 0 (tests keep the paper's r)
  front_shaping: 0.2        # ours (issue 30): ... and falls by up to 0.2 more as a wall ahead comes nearer than front_clearance
  front_clearance: 1.0      # m: twice D*, so a turn at a concave corner begins early (measured: docs/evidence.md)
ttd:
  q_low: -2.0               # ours: Q starts in [-2, -1), so untried actions outbid tried ones less (the paper: random negative values)
  q_high: -1.0
  beta: 0.35
  lmbda: 0.8
  gamma: 0.95
  m: 30
  soft_sigma: 0.5           # ours: soft states, each update also moves the state map's nearest Kohonen neighbours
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
advice:
  alphas: [1.7]             # advice2, the paper's support module (§5.3): one advice action, 1.7 x the fuzzy controller's turn
convergence:
  window: 2000              # the paper's 10 clean greedy minutes (ga_rl_general's 40 are for rooms never seen)
  confirm_steps: 2000       # ours: then 2000 more clean steps by the table held at the window's end, which is exported
  max_steps: 100000
logging:
  logger: csv
  log_every: 1000
  checkpoint_every: 10000
test:
  world: testing
  minutes: 10.0
