# GA + RL for your own rooms, as a committee (issue 30): five runs of `ga_rl_rooms.yaml` (the training
# world and six generated rooms; its settings below, unchanged) with seeds 5 * seed .. 5 * seed + 4, batched
# as one env into OUT/members/seed-N, and as the policy their majority vote in each state (the `committee`
# key, ours; torch_garl/learners/committee.py). A single run's failures in a room it never saw are mostly its
# seed's own, so five voting fail far less: ten committees (seeds 120, 121, 140, 141, 150-155 of this config)
# failed at most 2.0 times per 10 min in four held-out suites and never in the testing world, where single
# runs of ga_rl_rooms.yaml failed up to 13-107 times (docs/evidence.md, "The training set on thirty fresh
# seeds, and ten committees"). It costs five runs' robot time (about 1,300-1,700 simulated minutes), in
# about one run's wall time batched.
committee: 5
learner: ga_rl
seed: 0
som: general                 # the general mapper (protocol §2); the paper's is `default`
env:
  world: [training, gen-9191-000, gen-9191-001, gen-9191-002, gen-9191-003, gen-9191-004, gen-9191-005]
  room_steps: 500           # a robot moves to a room drawn again after 500 steps in one
  profile: noisy
  reward_shaping: 0.2       # ours: inside the band the reward is -0.2 |d_right - 0.5 m| / 0.65 m, not 0 (tests keep the paper's r)
  front_shaping: 0.2        # ours (issue 30): ... and falls by up to 0.2 more as a wall ahead comes nearer than front_clearance
  front_clearance: 1.0      # m: twice D*, so a turn at a concave corner begins early (measured: docs/evidence.md)
ttd:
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
  every_world: 300          # ... and converges only with 300 clean greedy steps in every room, beside the window
  window: 8000              # ours: 40 clean greedy minutes, not the paper's 10 (Q keeps learning the shaped reward on them; measured: docs/evidence.md)
  max_steps: 100000
logging:
  logger: csv
  log_every: 1000
  checkpoint_every: 10000
test:
  world: testing
  minutes: 10.0
