# The paper's car-following DDPG study (CORE-RL sec. 6.2, appendix E, reference notes):
# the learner drives car 4 of a 5-car chain, the bang-bang prior (Kp 0.4, Kd 0.5),
# 50-40 networks, 2600 episodes (of 99 steps: the transitions between 100 samples),
# 6 seeds, lambda in {0, 1, 2, 5, 10, 15} plus adaptive (lam_max 7, C 0.2).
# Meant for a GPU; on a 2-core CPU it takes hours.
#
# Adaptive lambda: the original (car/ddpg/add_ddpg_adaptive.py) uses lambda 6 at the
# first step of every episode and throughout episodes 0-50, then the TD-error rule; it
# also mixes with the PREVIOUS episode's mean lambda and floors it at 1 until episode
# 1000. This config expresses the first part (lam_warmup 6, warmup_episodes 51); the
# per-episode mean and the floor at 1 are not expressible here (per-step adaptive lambda).
# The original's adaptive script also used critic lr 1e-4 and tau 0.002; one sweep shares
# the fixed-lambda script's 1e-3 and 0.001 here.
#
# Data: the paper's experimental data are not public; "generated" is the project's
# human-platoon simulation (docs/car_following.md). For real data use
#   data: openacc:../shared/data/openacc-zalazone-human   (137 episodes)
# or the paper's file layout: data: mat:PATH/car_data_formatted_arc.mat
algo: ddpg
env:
  name: car_following
  params:
    data: generated
    follower: replay  # the paper: car 5 replays its recording
    random_push: true  # the original's push when a headway <= 6 m
prior:
  kind: bang_bang
  options: {}
sweep:
  seeds: 6
  seed: 0
  lams: [0, 1, 2, 5, 10, 15]
  adaptive: true
  episodes: 2600
  chunk_episodes: 50
  eval_every: 10
mixing:
  lam_max: 7.0
  lam_c: 0.2
  lam_warmup: 6.0
  warmup_episodes: 51
ddpg:
  hidden: [50, 40]
  buffer_size: 1000000
  batch_size: 64
  train_on: u_rl
  actor_lr: 1.0e-4
  critic_lr: 1.0e-3
  gamma: 0.99
  tau: 0.001
  noise_sigma: 0.3  # OU noise in m/s^2 (the original's defaults: sigma 0.3, theta 0.15, dt 0.01)
  noise_theta: 0.15
  noise_dt: 0.01
