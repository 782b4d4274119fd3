# The original's DDPG loop on the racecar at the CPU budget of racecar_ddpg_cpu.yaml: the
# per-episode mean lambda (10 for episodes 0-9, floored at 6 until episode 20, scaled like
# the CPU warm-up), time limit as terminal, OU noise never reset, updates once the buffer
# holds more than a batch (docs/learners.md).
algo: ddpg
env:
  name: racecar
  params:
    max_seconds: 30.0
    track: short
prior:
  kind: pid
  options: {}
sweep:
  seeds: 3
  seed: 0
  lams: [0, 5, 11, 20]
  adaptive: true
  episodes: 50
  chunk_episodes: 10
  eval_every: 10
mixing:
  lam_schedule: episode_mean
  lam_max: 40.0
  lam_c: 0.8
  lam_warmup: 10.0
  warmup_episodes: 10
  lam_floor: 6.0
  lam_floor_episodes: 20
ddpg:
  hidden: [64, 64]
  buffer_size: 100000
  batch_size: 32
  train_on: u_rl
  time_limit: terminal
  noise_reset: never
  train_start: more_than_batch
  actor_lr: 1.0e-4
  critic_lr: 1.0e-3
  gamma: 0.99
  tau: 0.001
  noise_sigma: 0.3
  noise_theta: 0.6
  noise_dt: 1.0
