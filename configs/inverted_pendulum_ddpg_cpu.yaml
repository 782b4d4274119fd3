# brax's inverted_pendulum (generalized pipeline) through envs_jax.brax_adapter, with a
# prior synthesized from the simulator itself (corerl_jax.priors.from_sim): LQR on the jacfwd
# linearization of a crude model (masses and lengths 30% too large; at 60% the LQR gain
# destabilizes the true discrete-time loop, benchmarks/reports/brax_tasks.md), checked on
# the true simulator from brax's initial distribution before anything compiles.
# CPU-sized like configs/cartpole_ddpg_cpu.yaml (the paper's grid, 64-64 networks) with:
# - 200-step episodes instead of brax's 1000 (8 s of simulated time at dt = 0.04 s);
# - 150 episodes (30k steps per run: about 10 minutes for the 42 runs on 2 cores);
# - OU noise scaled to brax's [-1, 1] action (0.03, the cartpole's 0.3 N of 10 N).
algo: ddpg
env:
  name: inverted_pendulum
  params: {episode_steps: 200}
prior:
  kind: lqr_from_sim
  options: {model_error: 0.3}
sweep:
  seeds: 6
  seed: 0
  lams: [0, 1, 2, 4, 8, 16]
  adaptive: true
  episodes: 150
  chunk_episodes: 10
  eval_every: 10
mixing:
  lam_max: 15.0
  lam_c: 0.3
  lam_warmup: 10.0
  warmup_episodes: 20
ddpg:
  hidden: [64, 64]
  buffer_size: 100000
  batch_size: 64
  train_on: u_rl
  actor_lr: 1.0e-4
  critic_lr: 1.0e-3
  gamma: 0.99
  tau: 0.001
  noise_sigma: 0.03
  noise_theta: 0.15
  noise_dt: 0.01
