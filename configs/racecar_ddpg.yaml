# The paper's TORCS DDPG study (sec. 6.3, appendix E) on the JAX racecar's 2 km speedway
# with the reference PID prior, sized for a GPU: 300-600 networks, 5 seeds x lambda in
# {0, 5, 11, 20} + adaptive (lam_max 40, C 0.8), 1000 episodes of up to 150 s.
# Where it differs from the original: docs/configs.md.
algo: ddpg
env:
  name: racecar
  params:
    max_seconds: 150.0
    track: speedway
prior:
  kind: pid
  options: {}
sweep:
  seeds: 5
  seed: 0
  lams: [0, 5, 11, 20]
  adaptive: true
  episodes: 1000
  chunk_episodes: 10
  eval_every: 10
mixing:
  lam_max: 40.0
  lam_c: 0.8
  lam_warmup: 10.0
  warmup_episodes: 50
ddpg:
  hidden: [300, 600]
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
