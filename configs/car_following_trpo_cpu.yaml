# CORE-RL TRPO on car-following, CPU-sized: the task, data, prior and lambda grid of
# car_following_ddpg_cpu.yaml with the TRPO settings of cartpole_trpo_cpu.yaml, except
# observation normalisation and reward scaling on, 50-40 networks and 1000 episodes.
# Not tuned (benchmarks/reports/car_following_trpo.md); the reasons: docs/configs.md.
algo: trpo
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
  episodes: 1000
  chunk_episodes: 100
  eval_every: 10
mixing:
  lam_max: 7.0
  lam_c: 0.2
  lam_warmup: 6.0
  warmup_episodes: 51
trpo:
  hidden: [50, 40]
  value_hidden: [50, 40]
  activation: relu
  n_envs: 10
  minibatch_size: 64
  epochs: 5
  normalize_obs: true
  reward_scaling: true
  cg_iters: 10
  backtrack_iters: 18
  gamma: 0.98
  gae_lambda: 0.95
  max_kl: 0.02
  cg_damping: 0.1
  backtrack_coef: 0.5
  vf_lr: 1.0e-3
  init_log_std: 0.0  # sigma 1 m/s^2
