# SAC under the H-infinity prior on the cartpole, CPU-sized (minutes on 2 cores): the
# budget of cartpole_ddpg_cpu.yaml (64-64 networks, 400 episodes, a 100k buffer that never
# wraps, batch 64, the same lambdas, adaptive rule and warm-up) with SAC's own defaults
# (SB3's / CleanRL's: lr 3e-4, tau 0.005, the temperature learned from 1 against a target
# entropy of -1 per action dimension), untuned (docs/learners.md).
algo: sac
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
sac:
  hidden: [64, 64]
  buffer_size: 100000
  batch_size: 64
  train_on: u_rl
  learn_alpha: true
  actor_lr: 3.0e-4
  critic_lr: 3.0e-4
  alpha_lr: 3.0e-4
  gamma: 0.99
  tau: 0.005
  alpha: 1.0
  target_entropy_per_dim: -1.0
