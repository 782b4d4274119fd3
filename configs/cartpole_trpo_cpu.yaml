# CPU default of the cartpole TRPO study (minutes on 2 cores): cartpole_trpo.yaml with 10
# episodes per update, KL bound 0.02, gamma 0.98 / GAE 0.95 and 3000 episodes.
# Each change and what it gained: docs/configs.md.
algo: trpo
env:
  name: cartpole
prior:
  kind: hinf
sweep:
  seeds: 6
  seed: 0
  lams: [0, 1, 2, 4, 8, 16]
  adaptive: true
  episodes: 3000
  chunk_episodes: 200
  eval_every: 10
mixing:
  lam_max: 8.0
  lam_c: 0.2
  lam_warmup: 10.0
  warmup_episodes: 100
trpo:
  hidden: [32, 32]
  value_hidden: [64, 64]
  activation: relu
  n_envs: 10
  minibatch_size: 64
  epochs: 5
  normalize_obs: false
  reward_scaling: false
  cg_iters: 10
  backtrack_iters: 18
  gamma: 0.98
  gae_lambda: 0.95
  max_kl: 0.02
  cg_damping: 0.1
  backtrack_coef: 0.5
  vf_lr: 1.0e-3
  init_log_std: 0.0
