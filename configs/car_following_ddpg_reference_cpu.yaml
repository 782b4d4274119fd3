# The original's DDPG loop on car-following at the CPU budget of car_following_ddpg_cpu.yaml:
# the per-episode mean lambda (from 6, floored at 1 until episode 1000), time limit as
# terminal, OU noise never reset, updates once the buffer holds more than a batch
# (docs/learners.md, "Options of the DDPG loop").
algo: ddpg
env:
  name: car_following
  params:
    data: generated
    follower: replay
    random_push: true
prior:
  kind: bang_bang
  options: {}
sweep:
  seeds: 6
  seed: 0
  lams: [0, 1, 2, 5, 10, 15]
  adaptive: true
  episodes: 400
  chunk_episodes: 20
  eval_every: 10
mixing:
  lam_schedule: episode_mean
  lam_max: 7.0
  lam_c: 0.2
  lam_warmup: 6.0
  warmup_episodes: 1
  lam_floor: 1.0
  lam_floor_episodes: 1000
ddpg:
  hidden: [50, 40]
  buffer_size: 100000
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
