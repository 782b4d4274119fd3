# racecar_ddpg.yaml on TORCS' own CG Speedway 1, sized for a GPU: track g-track-1, read
# from TORCS' data (needs the torcs-data package or TORCS_DATA_DIR), with TORCS' SCR car
# (envs_jax.racecar.SCR_CAR, calibrated against a real SCR server, docs/torcs.md); 7143
# steps of 21 ms per 150 s.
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
