# SAC on the car-following study, CPU-sized (minutes on 2 cores). Every value SAC shares
# with DDPG is car_following_ddpg_cpu.yaml's (50-40 networks, 400 episodes, a 100k buffer,
# batch 64, lr 1e-4 / 1e-3, gamma 0.99, tau 0.001, the lambdas and the adaptive rule); its
# own are SB3's / CleanRL's defaults (alpha learned from 1 against -1 per dim).
algo: sac
env:
  name: car_following
  params:
    data: generated
    follower: replay
    random_push: true
prior:
  kind: bang_bang
  options: {}
sweep:
  seeds: 6
  seed: 0
  lams: [0, 1, 2, 5, 10, 15]
  adaptive: true
  episodes: 400
  chunk_episodes: 20
  eval_every: 10
mixing:
  lam_max: 7.0
  lam_c: 0.2
  lam_warmup: 6.0
  warmup_episodes: 51
sac:
  hidden: [50, 40]
  buffer_size: 100000
  batch_size: 64
  train_on: u_rl
  actor_lr: 1.0e-4
  critic_lr: 1.0e-3
  gamma: 0.99
  tau: 0.001
  learn_alpha: true
  alpha_lr: 3.0e-4
  alpha: 1.0
  target_entropy_per_dim: -1.0
