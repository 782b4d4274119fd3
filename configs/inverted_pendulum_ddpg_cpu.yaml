# brax's inverted_pendulum with an LQR prior from the simulator, CPU-sized: through
# envs_jax.brax_adapter, the prior synthesized on a crude model 30% too large, sized like
# cartpole_ddpg_cpu.yaml, 200-step episodes, 150 episodes, OU noise 0.03 on brax's [-1, 1] action.
# benchmarks/reports/brax_tasks.md; why these choices: docs/configs.md.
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
