# CPU default for the racecar: the paper's TORCS grid and DDPG settings (see
# racecar_ddpg.yaml), shrunk to finish in about 5-10 minutes on 2 cores:
# - 20 s episodes (1000 steps) instead of 150 s: the prior covers about 460 m of the
#   2050 m lap in 20 s, so NO lap is completed and lap_time / prior_lap_time are NaN;
#   the reward (speed along the track) and progress_m compare the policies instead. A
#   lap needs max_seconds >= 80 (the prior's lap is about 77 s), 4x the cost per episode;
# - 64-64 networks instead of 300-600; 2 seeds; 60 episodes (60k steps per run, the
#   buffer never wraps) and a 10-episode warm-up of the adaptive lambda instead of 50.
# Measured: 4 vmapped runs of 64-64 DDPG on this env do about 1.5k learner steps/s
# (plus as many prior steps) in one process on a shared 2-core machine.
algo: ddpg
env:
  name: racecar
  params:
    max_seconds: 20.0
prior:
  kind: pid
  options: {}
sweep:
  seeds: 2
  seed: 0
  lams: [0, 5, 11, 20]
  adaptive: true
  episodes: 60
  chunk_episodes: 10
  eval_every: 10
ddpg:
  hidden: [64, 64]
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
  lam_max: 40.0
  lam_c: 0.8
  lam_warmup: 10.0
  warmup_episodes: 10
