# A few seconds on one core: the racecar for tests only (short track, 2 s episodes).
algo: ddpg
env:
  name: racecar
  params:
    max_seconds: 2.0
    track: short
prior:
  kind: pid
  options: {}
sweep:
  seeds: 2
  lams: [0, 5]
  adaptive: true
  episodes: 4
  chunk_episodes: 2
  eval_every: 2
mixing:
  lam_max: 40.0
  lam_c: 0.8
  warmup_episodes: 2
ddpg:
  hidden: [16, 16]
  buffer_size: 1000
  batch_size: 16
