# The paper's cartpole PPO (appendix G) with the reference PPO script's settings, sized for
# a GPU: 4000-step batches, clip 0.1 (also on the value), policy 64-64, value 400-400,
# adaptive lam_max 10, C 0.2, 20000 episodes. cartpole_ppo_cpu.yaml is for 2 cores.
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
  episodes: 20000
  chunk_episodes: 400
  eval_every: 10
mixing:
  lam_max: 10.0
  lam_c: 0.2
  lam_warmup: 10.0
  warmup_episodes: 50
ppo:
  hidden: [64, 64]
  value_hidden: [400, 400]
  activation: relu
  n_envs: 40
  minibatch_size: 32
  epochs: 10
  normalize_obs: false
  reward_scaling: true
  clip_value: true
  lr: 1.0e-3
  gamma: 0.98
  gae_lambda: 0.95
  clip_eps: 0.1
  vf_coef: 1.0
  ent_coef: 0.0
  init_log_std: 0.0
  max_grad_norm: 0.0
