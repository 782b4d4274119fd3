# CPU default of the cartpole PPO study (minutes on 2 cores): cartpole_ppo.yaml with 10
# episodes per update instead of 40, clip 0.2 without value clipping, 64-64 tanh networks
# and 3000 episodes. Each change and what it gained: docs/configs.md.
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
