# CORE-RL PPO on car-following, CPU-sized: the task, data, prior and lambda grid of
# car_following_ddpg_cpu.yaml with the PPO settings of cartpole_ppo_cpu.yaml, except
# observation normalisation on, 50-40 networks and 1000 episodes (100 updates of 10).
# Not tuned (benchmarks/reports/car_following_ppo.md); the reasons: docs/configs.md.
algo: ppo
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
ppo:
  hidden: [50, 40]
  value_hidden: [50, 40]
  activation: tanh
  n_envs: 10
  minibatch_size: 32
  epochs: 10
  normalize_obs: true
  reward_scaling: true
  clip_value: false
  lr: 1.0e-3
  gamma: 0.98
  gae_lambda: 0.95
  clip_eps: 0.2
  vf_coef: 1.0
  ent_coef: 0.0
  init_log_std: 0.0  # sigma 1 m/s^2
  max_grad_norm: 0.0
