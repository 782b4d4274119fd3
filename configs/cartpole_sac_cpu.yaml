# SAC under the H-infinity prior on the cartpole, CPU-sized (minutes on 2 cores). Every
# value SAC shares with DDPG is cartpole_ddpg_cpu.yaml's (64-64 networks, 400 episodes, a
# 100k buffer, batch 64, lr 1e-4 / 1e-3, gamma 0.99, tau 0.001, the lambdas and the adaptive
# rule); its own are SB3's / CleanRL's defaults (the temperature learned from 1 at lr 3e-4
# against a target entropy of -1 per action dimension). Why: docs/configs.md.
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
  actor_lr: 1.0e-4
  critic_lr: 1.0e-3
  alpha_lr: 3.0e-4
  gamma: 0.99
  tau: 0.001
  alpha: 1.0
  target_entropy_per_dim: -1.0
