# CPU default of the cartpole TRPO study: the paper's grid (6 seeds, lambda in
# {0,1,2,4,8,16} + adaptive) and the reference TRPO's settings, changed where 2 cores
# need it (each measured with 2 seeds x lambda in {1, 4}, 2000 episodes):
# - 10 episodes (1000 steps) per update instead of 40: four times as many updates;
# - KL bound 0.02 instead of 0.006, and gamma 0.98 / GAE 0.95 (the PPO script's) instead
#   of 0.995 / 0.98: lambda = 1 reached +106 over the prior, against +16 with the
#   reference values (both with 10 episodes per update);
# - 3000 episodes (300 updates) instead of 40000.
algo: trpo
env:
  name: cartpole
prior:
  kind: hinf
sweep:
  seeds: 6
  seed: 0
  lams: [0, 1, 2, 4, 8, 16]
  adaptive: true
  episodes: 3000
  chunk_episodes: 200
  eval_every: 10
mixing:
  lam_max: 8.0
  lam_c: 0.2
  lam_warmup: 10.0
  warmup_episodes: 100
trpo:
  hidden: [32, 32]
  value_hidden: [64, 64]
  activation: relu
  n_envs: 10
  minibatch_size: 64
  epochs: 5
  normalize_obs: false
  reward_scaling: false
  cg_iters: 10
  backtrack_iters: 18
  gamma: 0.98
  gae_lambda: 0.95
  max_kl: 0.02
  cg_damping: 0.1
  backtrack_coef: 0.5
  vf_lr: 1.0e-3
  init_log_std: 0.0
