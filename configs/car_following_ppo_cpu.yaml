# CPU config of CORE-RL PPO on car-following (the paper ran DDPG only on this task; its
# appendix G runs PPO/TRPO on the cartpole). The car-following task, data and prior of
# configs/car_following_ddpg_cpu.yaml, the paper's lambda grid {0, 1, 2, 5, 10, 15} +
# adaptive (lam_max 7, C 0.2, lambda 6 for the first 51 episodes, as the DDPG config),
# and the PPO settings of configs/cartpole_ppo_cpu.yaml, except:
# - observation normalisation on: headways (~20 m) and speeds (~16 m/s) are far from the
#   unit scale the cartpole's states have; the prior always sees the raw observation;
# - 50-40 networks (the paper's DDPG sizes for this task) for the policy and the value;
# - 1000 episodes of 99 steps = 100 updates of 10 episodes.
# Not tuned: checked only to run through the sweep (see the car-following report).
algo: ppo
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
  episodes: 1000
  chunk_episodes: 100
  eval_every: 10
mixing:
  lam_max: 7.0
  lam_c: 0.2
  lam_warmup: 6.0
  warmup_episodes: 51
ppo:
  hidden: [50, 40]
  value_hidden: [50, 40]
  activation: tanh
  n_envs: 10
  minibatch_size: 32
  epochs: 10
  normalize_obs: true
  reward_scaling: true
  clip_value: false
  lr: 1.0e-3
  gamma: 0.98
  gae_lambda: 0.95
  clip_eps: 0.2
  vf_coef: 1.0
  ent_coef: 0.0
  init_log_std: 0.0  # sigma 1 m/s^2
  max_grad_norm: 0.0
