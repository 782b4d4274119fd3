# MuJoCo Playground's cartpole balance task (MJX) with an LQR prior from the simulator,
# CPU-sized: needs pip install "corerl-jax[playground]", the prior synthesized on a crude
# model 60% too large, sized like cartpole_ddpg_cpu.yaml, 200-step episodes, 200 episodes, OU noise 0.03.
# benchmarks/reports/playground_tasks.md.
algo: ddpg
env:
  name: playground_cartpole_balance
  params: {episode_steps: 200}
prior:
  kind: lqr_from_sim
  options: {model_error: 0.6}
sweep:
  seeds: 6
  seed: 0
  lams: [0, 1, 2, 4, 8, 16]
  adaptive: true
  episodes: 200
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
