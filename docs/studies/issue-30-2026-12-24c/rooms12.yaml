# study: ga_rl_rooms.yaml with six more rooms (worlds generate --seed 9393 --count 6 --chamfer 0.21 --proof-profile noisy --proof-seeds 3)
# GA + RL for your own rooms (issue 30): `ga_rl_general.yaml` learnt in a training set, not in the
# training world alone: the training world and six generated rooms (envs/gen-9191-000 .. 005, ours:
# `torch-garl worlds generate --seed 9191 --count 6 --chamfer 0.21 --proof-profile noisy --proof-seeds 3`,
# each proved with both sonars; doorways, notches, alcoves, pillars, curved walls and concave corners
# of 57-133 deg, six of them under 70 deg). The robot moves to a room drawn again every 500 steps and
# the converging greedy run must also run 300 clean steps in every room (protocol §1, §7). Everything
# else is `ga_rl_general.yaml`'s (its comments say what and why). It learns in about 2.5 times the
# robot time and fails far less in rooms it never saw: docs/evidence.md, "Five levers on seeds
# 600-609" and "The recommended config on fresh seeds".
learner: ga_rl
seed: 0
som: general                 # the general mapper (protocol §2); the paper's is `default`
env:
  world: [training, gen-9191-000, gen-9191-001, gen-9191-002, gen-9191-003, gen-9191-004, gen-9191-005, /work/study/gen9393/room-000.yaml, /work/study/gen9393/room-001.yaml, /work/study/gen9393/room-002.yaml, /work/study/gen9393/room-003.yaml, /work/study/gen9393/room-004.yaml, /work/study/gen9393/room-005.yaml]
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
