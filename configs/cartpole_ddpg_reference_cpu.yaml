# The original's DDPG loop on the cartpole at the paper's 1500 episodes, 64-64 networks:
# time limit as terminal, OU noise never reset, updates once the buffer holds more than a
# batch, lam_warmup for episodes 0-50 and at each episode's first step (docs/learners.md,
# "Options of the DDPG loop"). benchmarks/reports/ddpg_loop_options.md.
algo: ddpg
env:
  name: cartpole
prior:
  kind: hinf
sweep:
  seeds: 6
  seed: 0
  lams: [0, 1, 2, 4, 8, 16]
  adaptive: true
  episodes: 1500
  chunk_episodes: 50
  eval_every: 10
mixing:
  lam_schedule: per_step
  lam_max: 15.0
  lam_c: 0.3
  lam_warmup: 10.0
  warmup_episodes: 51
ddpg:
  hidden: [64, 64]
  buffer_size: 150000
  batch_size: 64
  train_on: u_rl
  time_limit: terminal
  noise_reset: never
  train_start: more_than_batch
  actor_lr: 1.0e-4
  critic_lr: 1.0e-3
  gamma: 0.99
  tau: 0.001
  noise_sigma: 0.3
  noise_theta: 0.15
  noise_dt: 0.01
