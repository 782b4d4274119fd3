# CPU default for the racecar (minutes on 2 cores): racecar_ddpg.yaml on the 654 m short
# track with 30 s episodes (a timed lap fits), 64-64 networks, 3 seeds, 50 episodes and a
# 10-episode warm-up of the adaptive lambda. benchmarks/reports/racecar.md; docs/configs.md.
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
  lam_max: 40.0
  lam_c: 0.8
  lam_warmup: 10.0
  warmup_episodes: 10
ddpg:
  hidden: [64, 64]
  buffer_size: 100000
  batch_size: 32
  train_on: u_rl
  actor_lr: 1.0e-4
  critic_lr: 1.0e-3
  gamma: 0.99
  tau: 0.001
  noise_sigma: 0.3
  noise_theta: 0.6
  noise_dt: 1.0
