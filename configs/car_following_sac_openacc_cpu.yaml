# SAC on the car-following study on recorded OpenACC traffic, CPU-sized: car_following_sac_cpu.yaml
# with the human-driven OpenACC ZalaZone runs instead of the generator. The files are not
# shipped: set env.params.data_path (copy this file with corerl-sweep --show-config) or
# CORERL_JAX_OPENACC_DIR to their folder; docs/car_following.md says where to get them.
# benchmarks/reports/car_following_sac.md has this study's results.
algo: sac
env:
  name: car_following
  params:
    data: openacc        # the folder: data_path below, else $CORERL_JAX_OPENACC_DIR
    # data_path: /path/to/openacc-zalazone-human
    driving: human       # the files' ACC flag: human, acc or both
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
sac:
  hidden: [50, 40]
  buffer_size: 100000
  batch_size: 64
  train_on: u_rl
  actor_lr: 1.0e-4
  critic_lr: 1.0e-3
  gamma: 0.99
  tau: 0.001
  learn_alpha: true
  alpha_lr: 3.0e-4
  alpha: 1.0
  target_entropy_per_dim: -1.0
