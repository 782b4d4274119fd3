# TD3 under the H-infinity prior on the cartpole, CPU-sized (minutes on 2 cores): the
# budget of cartpole_ddpg_cpu.yaml (64-64 networks, 400 episodes, a 100k buffer that never
# wraps, batch 64, the same lambdas, adaptive rule and warm-up) with TD3's own defaults
# (the TD3 paper's / CleanRL's: lr 3e-4, tau 0.005, noise 0.1 / 0.2 clipped at 0.5 of the
# half-range, actor and targets every 2nd update), untuned (docs/learners.md).
algo: td3
env:
  name: cartpole
prior:
  kind: hinf
sweep:
  seeds: 6
  seed: 0
  lams: [0, 1, 2, 4, 8, 16]
  adaptive: true
  episodes: 400
  chunk_episodes: 20
  eval_every: 10
mixing:
  lam_max: 15.0
  lam_c: 0.3
  lam_warmup: 10.0
  warmup_episodes: 50
td3:
  hidden: [64, 64]
  buffer_size: 100000
  batch_size: 64
  train_on: u_rl
  actor_lr: 3.0e-4
  critic_lr: 3.0e-4
  gamma: 0.99
  tau: 0.005
  exploration_noise: 0.1
  policy_noise: 0.2
  noise_clip: 0.5
  policy_delay: 2
