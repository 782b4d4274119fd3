# A few seconds on one core: for tests only.
algo: trpo
env:
  name: cartpole
prior:
  kind: hinf
sweep:
  seeds: 2
  lams: [0, 4]
  adaptive: true
  episodes: 8
  chunk_episodes: 4
  eval_every: 4
mixing:
  warmup_episodes: 4
  lam_max: 8.0
  lam_c: 0.2
trpo:
  hidden: [16, 16]
  value_hidden: [16, 16]
  n_envs: 4
  minibatch_size: 100
  cg_iters: 4
  backtrack_iters: 4
  epochs: 2
