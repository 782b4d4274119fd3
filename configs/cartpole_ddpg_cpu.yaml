# CPU default: the paper's grid (6 seeds, lambda in {0,1,2,4,8,16} + adaptive) and DDPG
# settings, shrunk to finish in a few minutes on 2 cores:
# - 64-64 networks instead of 400-300 (about 30x fewer flops per gradient step; the
#   reference notes' calibration shows the paper's shape with 64-64);
# - 400 episodes instead of 1500 (with ~100 episodes only lambda >= 16 and adaptive beat
#   the prior; by a few hundred, intermediate lambdas do);
# - a 100k-transition buffer (400 episodes x 100 steps = 40k transitions: never wraps,
#   so this is equivalent to the paper's 1e6 here, at a tenth of the memory).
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
  episodes: 400
  chunk_episodes: 20
  eval_every: 10
mixing:
  lam_max: 15.0
  lam_c: 0.3
  lam_warmup: 10.0
  warmup_episodes: 50
ddpg:
  hidden: [64, 64]
  buffer_size: 100000
  batch_size: 64
  train_on: u_rl
  actor_lr: 1.0e-4
  critic_lr: 1.0e-3
  gamma: 0.99
  tau: 0.001
  noise_sigma: 0.3
  noise_theta: 0.15
  noise_dt: 0.01
