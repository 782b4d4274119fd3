# CPU default of the car-following study: the paper's grid (6 seeds, lambda in
# {0, 1, 2, 5, 10, 15} + adaptive) and DDPG settings (50-40 networks are already small),
# shrunk to finish in a few minutes on 2 cores:
# - 400 episodes instead of 2600 (measured on a loaded 2-core machine: 42 vmapped runs
#   at ~6.9 k env-steps/s summed in one process, so ~4 min for 400 episodes); compile
#   7.4-10.4 s cold and 0.7-0.8 s with the compilation and program caches warm on an
#   idle 2-core Intel Xeon (2026-12-18); on an AMD EPYC (2026-12-21) 6.2 s cold (5.9-6.3)
#   and 0.6 s warm with the machine idle (the code before the random draws were computed
#   once: 13.1 s cold, 10.9-14.6, in a slow phase of the machine; README, Performance);
# - a 100k-transition buffer (400 episodes x 99 steps = 39.6k transitions: never wraps,
#   so this is equivalent to the paper's 1e6 here).
# For benchmarks/reports/car_following.md, with other jobs on the 2 cores (load average
# 6-10), the sweeps ran 14-23 min; 400 episodes show the paper's shape (an intermediate lambda best, the
# spread falling for lambda >= 2, collisions only at small lambda).
# The adaptive-lambda warm-up follows the original as closely as the config allows: see
# configs/car_following_ddpg.yaml.
algo: ddpg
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
  episodes: 400
  chunk_episodes: 20
  eval_every: 10
mixing:
  lam_max: 7.0
  lam_c: 0.2
  lam_warmup: 6.0
  warmup_episodes: 51
ddpg:
  hidden: [50, 40]
  buffer_size: 100000
  batch_size: 64
  train_on: u_rl
  actor_lr: 1.0e-4
  critic_lr: 1.0e-3
  gamma: 0.99
  tau: 0.001
  noise_sigma: 0.3
  noise_theta: 0.15
  noise_dt: 0.01
