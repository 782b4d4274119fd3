# The ORIGINAL's DDPG loop on car-following (its car adaptive script), with the CPU budget of
# configs/car_following_ddpg_cpu.yaml (400 episodes instead of 2600; everything else the
# same): every option in which the original differs from this project's defaults
# (docs/learners.md, "Options of the DDPG loop"):
# - lam_schedule: episode_mean: each episode mixes with the MEAN lambda of the previous
#   one; it starts at 6 (lam_warmup 6 for episode 0) and is floored at 1 until episode 1000
#   (so for the whole of this 400-episode budget);
# - time_limit: terminal, noise_reset: never, train_start: more_than_batch (as the
#   cartpole script).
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
