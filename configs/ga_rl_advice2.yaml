# GA + RL with the support module (paper §3.2, §4.1, §5.3; protocol §6): one advice block,
# advice2 = 1.7 x theta_fuzzy, adds an action to A*; random chromosomes take it with probability P_SM(s).
learner: ga_rl
seed: 0
som: default
env:
  world: training
  profile: noisy
ttd:
  beta: 0.35
  lmbda: 0.8
  gamma: 0.95
  m: 30
ga:
  population: 20            # 1 greedy + 6 random + 13 bred (paper §5.2)
  n_greedy: 1
  n_random: 6
  solve_steps: 100          # a chromosome that controls the robot 100 steps (30 s) solves the problem
  max_generations: 30
  patience: 5               # give up early when the best fitness stalls this many generations
convergence:
  window: 2000
  max_steps: 100000
logging:
  logger: csv
  log_every: 1000
  checkpoint_every: 10000
advice:
  alphas: [1.7]
  fuzzy: ""                # the shipped configs/fuzzy.yaml
test:
  world: testing
  minutes: 10.0
