# gymnax's Pendulum-v1 with an upright LQR prior from the simulator, CPU-sized: through
# envs_jax.gymnax_adapter (gymnax's own step, reward and 200-step time limit), the LQR
# synthesized on a crude model 60% too heavy and too long. The task starts anywhere on
# the circle and the torque (2) cannot hold the rod beyond ~0.4 rad, so no linear law
# swings it up: require_stable is false, and the prior helps only near the top.
# 150 episodes (30k steps), OU noise 0.2 (10% of the torque limit); docs/configs.md.
algo: ddpg
env:
  name: "gymnax:Pendulum-v1"
  params: {episode_steps: 200}
prior:
  kind: lqr_from_sim
  options: {model_error: 0.6, require_stable: false, check_states: 64}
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
  actor_lr: 1.0e-3
  critic_lr: 1.0e-3
  gamma: 0.99
  tau: 0.005
  noise_sigma: 0.2
  noise_theta: 0.15
  noise_dt: 0.05
