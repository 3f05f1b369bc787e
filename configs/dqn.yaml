# The baseline a user would pick today: TorchRL's stock DQN on the raw sonar, under the TTD learner's
# protocol (same env, reward, failures, restarts, greedy trials and convergence test; protocol §3, §7).
learner: dqn
seed: 0
som: default                # the SOM shipped with torch_garl (torch-garl som build-default)
env:
  world: training
  profile: noisy            # protocol §1: learning and testing use the noisy sonar
dqn:
  hidden: [64, 64]
  lr: 0.001
  gamma: 0.95
  buffer_size: 50000
  batch_size: 64
  warmup: 500
  train_every: 1
  target_update: 0.01
  eps_start: 1.0
  eps_end: 0.05
  eps_steps: 20000
  test_every: 10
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
