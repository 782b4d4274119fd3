# The ORIGINAL's DDPG loop on the cartpole at the paper's budget, on a CPU: every option in
# which the authors' cartpole script differs from this project's defaults (docs/learners.md,
# "Options of the DDPG loop"), 1500 episodes (the paper's), 6 seeds x lambda in
# {0, 1, 2, 4, 8, 16} + adaptive. Networks 64-64 instead of the paper's 400-300 (about 30x
# fewer flops per gradient step; configs/cartpole_ddpg.yaml has the paper's sizes).
# - time_limit: terminal: the 100th step is stored as terminal (target y = r there);
# - noise_reset: never: the OU process is created once and wanders on across episodes;
# - train_start: more_than_batch: updates start once the buffer holds MORE than a batch;
# - warmup_episodes: 51: the adaptive rule switches on with `i > 50` (episodes 0..50 use
#   lam_warmup), and at every episode's first step (j = 0);
# - lam_schedule: per_step (the cartpole script's), delta from the target networks.
# 42 runs x 150k steps; a 150k buffer so that it never wraps (the paper's 1e6 is the same
# here).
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
