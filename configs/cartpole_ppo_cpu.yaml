# CPU default of the cartpole PPO study: the paper's grid (6 seeds, lambda in
# {0,1,2,4,8,16} + adaptive) and the reference PPO's settings, changed where 2 cores
# need it (each measured with 2 seeds x lambda in {1, 4}, 2000 episodes):
# - 10 episodes (1000 steps) per update instead of 40: four times as many updates for
#   the same episodes (at 2000 episodes, lambda = 1 reached +131 over the prior with 10,
#   still -4564 with 40);
# - clip 0.2 instead of 0.1 (+161 vs +131 at lambda = 1; lambda = 4 about the same);
# - no value clipping: the reference clips the value by the same eps in scaled-return
#   units, which lets V move only 0.1 per update towards returns of about -50;
# - 64-64 tanh networks for the policy and the value, 3000 episodes (300 updates).
algo: ppo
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
  lam_max: 10.0
  lam_c: 0.2
  lam_warmup: 10.0
  warmup_episodes: 50
ppo:
  hidden: [64, 64]
  value_hidden: [64, 64]
  activation: tanh
  n_envs: 10
  minibatch_size: 32
  epochs: 10
  normalize_obs: false
  reward_scaling: true
  clip_value: false
  lr: 1.0e-3
  gamma: 0.98
  gae_lambda: 0.95
  clip_eps: 0.2
  vf_coef: 1.0
  ent_coef: 0.0
  init_log_std: 0.0
  max_grad_norm: 0.0
