# The paper's car-following DDPG study (sec. 6.2, appendix E), sized for a GPU (hours on 2
# cores): car 4 of a 5-car chain learns beside the bang-bang prior, 50-40 networks, 2600
# episodes, 6 seeds x lambda in {0, 1, 2, 5, 10, 15} + adaptive (lam_max 7, C 0.2).
# Traffic: the built-in generator; `data: openacc:PATH` or `mat:PATH` for recorded data.
# Where it differs from the original: docs/configs.md.
algo: ddpg
env:
  name: car_following
  params:
    data: generated
    follower: replay  # the paper: car 5 replays its recording
    random_push: true  # the original's push when a headway <= 6 m
prior:
  kind: bang_bang
  options: {}
sweep:
  seeds: 6
  seed: 0
  lams: [0, 1, 2, 5, 10, 15]
  adaptive: true
  episodes: 2600
  chunk_episodes: 50
  eval_every: 10
mixing:
  lam_max: 7.0
  lam_c: 0.2
  lam_warmup: 6.0
  warmup_episodes: 51
ddpg:
  hidden: [50, 40]
  buffer_size: 1000000
  batch_size: 64
  train_on: u_rl
  actor_lr: 1.0e-4
  critic_lr: 1.0e-3
  gamma: 0.99
  tau: 0.001
  noise_sigma: 0.3  # OU noise in m/s^2 (the original's defaults: sigma 0.3, theta 0.15, dt 0.01)
  noise_theta: 0.15
  noise_dt: 0.01
