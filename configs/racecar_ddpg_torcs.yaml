# The paper's TORCS DDPG study on CG Speedway 1 itself (track g-track-1, read from
# TORCS' data: needs the torcs-data package or TORCS_DATA_DIR) with TORCS' SCR car
# (envs_jax.racecar.SCR_CAR, calibrated against a real SCR server, docs/torcs.md).
# Otherwise as configs/racecar_ddpg.yaml (CORE-RL sec. 6.3, appendix E, reference notes),
# with the reference PID prior:
# 300-600 networks (the original's two hidden layers), batch 32, buffer 1e5, lr 1e-4 /
# 1e-3, gamma 0.99, tau 1e-3, 5 seeds, 1000 episodes of at most 150 s (7143 steps of 21 ms; the
# paper's lap time-out; the original's script ran 6000 steps), lambda in {0, 5, 11, 20}
# (11 is the script's fixed value) plus adaptive (lam_max 40, C 0.8, lambda 10 during the
# first 50 episodes). Differences: one OU process for all three actions, not annealed
# (the original: per-action OU annealed to 0 over 1e5 steps); the original's floor of
# lambda 6 before episode 100 is not modelled. Meant for a GPU: 1000 x 7143 learner
# steps per run.
algo: ddpg
env:
  name: racecar
  params:
    max_seconds: 150.0
    track: g-track-1
prior:
  kind: pid
  options: {}
sweep:
  seeds: 5
  seed: 0
  lams: [0, 5, 11, 20]
  adaptive: true
  episodes: 1000
  chunk_episodes: 10
  eval_every: 10
mixing:
  lam_max: 40.0
  lam_c: 0.8
  lam_warmup: 10.0
  warmup_episodes: 50
ddpg:
  hidden: [300, 600]
  buffer_size: 100000
  batch_size: 32
  train_on: u_rl
  actor_lr: 1.0e-4
  critic_lr: 1.0e-3
  gamma: 0.99
  tau: 0.001
  noise_sigma: 0.3
  noise_theta: 0.6
  noise_dt: 1.0
