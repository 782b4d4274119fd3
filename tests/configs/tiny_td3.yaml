# A few seconds on one core: TD3 for tests only.
algo: td3
env:
  name: cartpole
prior:
  kind: hinf
sweep:
  seeds: 2
  lams: [0, 4]
  adaptive: true
  episodes: 6
  chunk_episodes: 1
  eval_every: 2
mixing:
  warmup_episodes: 2
td3:
  hidden: [16, 16]
  buffer_size: 1000
  batch_size: 16
