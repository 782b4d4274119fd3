# The paper's cartpole TRPO (appendix G) with the reference TRPO script's settings, sized
# for a GPU: KL bound 0.006, policy 32-32, 4000-step batches, 40000 episodes, adaptive
# lam_max 8, C 0.2; the value is fitted by Adam (the reference: under a trust region).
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
  episodes: 40000
  chunk_episodes: 800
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
  n_envs: 40
  minibatch_size: 64
  epochs: 5
  normalize_obs: false
  reward_scaling: false
  cg_iters: 10
  backtrack_iters: 18
  gamma: 0.995
  gae_lambda: 0.98
  max_kl: 0.006
  cg_damping: 0.1
  backtrack_coef: 0.5
  vf_lr: 1.0e-3
  init_log_std: 0.0
