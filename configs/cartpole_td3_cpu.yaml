# TD3 under the H-infinity prior on the cartpole, CPU-sized (minutes on 2 cores). Every
# value TD3 shares with DDPG is cartpole_ddpg_cpu.yaml's (64-64 networks, 400 episodes, a
# 100k buffer, batch 64, lr 1e-4 / 1e-3, gamma 0.99, tau 0.001, the lambdas and the adaptive
# rule); its own are the TD3 paper's / CleanRL's defaults (noise 0.1 and 0.2 clipped at 0.5
# of the half-range, actor and targets every 2nd update). Why: docs/configs.md.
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
  actor_lr: 1.0e-4
  critic_lr: 1.0e-3
  gamma: 0.99
  tau: 0.001
  exploration_noise: 0.1
  policy_noise: 0.2
  noise_clip: 0.5
  policy_delay: 2
