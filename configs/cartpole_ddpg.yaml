# The paper's cartpole DDPG study (sec. 6.1, appendix E), sized for a GPU (hours on 2
# cores): 400-300 networks, 1500 episodes of 100 steps, 6 seeds x lambda in
# {0, 1, 2, 4, 8, 16} + adaptive (lam_max 15, C 0.3, lambda 10 for the first 50 episodes).
algo: ddpg
env:
  name: cartpole
prior:
  kind: hinf
sweep:
  seeds: 6
  seed: 0
  lams: [0, 1, 2, 4, 8, 16]
  adaptive: true
  episodes: 1500
  chunk_episodes: 25
  eval_every: 10
mixing:
  lam_max: 15.0
  lam_c: 0.3
  lam_warmup: 10.0
  warmup_episodes: 50
ddpg:
  hidden: [400, 300]
  buffer_size: 1000000
  batch_size: 64
  train_on: u_rl
  actor_lr: 1.0e-4
  critic_lr: 1.0e-3
  gamma: 0.99
  tau: 0.001
  noise_sigma: 0.3
  noise_theta: 0.15
  noise_dt: 0.01
