# The TTD(lambda, m) baseline with Boltzmann exploration (paper §5.1, protocol §4, §5, §7).
learner: ttd
seed: 0
som: default                # the SOM shipped with torch_garl (torch-garl som build-default)
env:
  world: training
  profile: noisy            # protocol §1: learning and testing use the noisy sonar
ttd:
  beta: 0.35
  lmbda: 0.8
  gamma: 0.95
  m: 30
boltzmann:
  t0: 1.0
  decay: 0.999
  floor: 0.01
convergence:
  window: 2000              # 10 simulated minutes without a failure
  test_every: 10            # a greedy trial after every 10th failure
  max_steps: 100000
logging:
  logger: csv
  log_every: 1000
  checkpoint_every: 10000
test:
  world: testing
  minutes: 10.0
