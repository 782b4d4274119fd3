# CPU default for the racecar: the paper's TORCS grid and DDPG settings (see
# racecar_ddpg.yaml), shrunk to finish in minutes on 2 cores:
# - the short track (654 m, envs_jax/track.py SHORT_HALF) instead of the 2050 m speedway,
#   and 30 s episodes (1500 steps) instead of 150 s: the prior laps the short track in
#   27.5 s, so its lap and any lap at most 9% slower are timed (lap_time,
#   prior_lap_time); on the speedway a timed lap needs >= 80 s episodes, 2.7x the cost;
# - 64-64 networks instead of 300-600; 3 seeds instead of 5; 50 episodes (75k steps per
#   run, the buffer never wraps) and a 10-episode warm-up of the adaptive lambda
#   instead of 50.
# Measured (benchmarks/reports/racecar.md): 15 runs in one process, compile 118 s, run
# 665 s (1.7k learner steps/s for all runs together, 13.3 s per episode of all runs),
# 340 s of CPU time, on a 2-core machine shared with other jobs (load about 10); on an
# idle 2-core machine: compile 9.1-10.0 s cold (three runs, median 9.2), 0.9 s warm
# on an Intel Xeon (2026-12-18); on an AMD EPYC (2026-12-21), 8.5 s cold (7.9-9.1),
# 0.9 s warm with the machine idle (the code before the random draws were computed
# once: 8.8 s, 7.6-10.6; and 16.1 s, 14.4-17.9, in a slow phase; README, Performance),
# and 146 s of running (7.7 k env steps/s, runs/racecar_loop in
# benchmarks/reports/ddpg_loop_options.md).
algo: ddpg
env:
  name: racecar
  params:
    max_seconds: 30.0
    track: short
prior:
  kind: pid
  options: {}
sweep:
  seeds: 3
  seed: 0
  lams: [0, 5, 11, 20]
  adaptive: true
  episodes: 50
  chunk_episodes: 10
  eval_every: 10
mixing:
  lam_max: 40.0
  lam_c: 0.8
  lam_warmup: 10.0
  warmup_episodes: 10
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
