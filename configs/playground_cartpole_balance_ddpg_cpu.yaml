# MuJoCo Playground's dm_control-suite cartpole, balance task (MJX, envs_jax.playground_adapter;
# needs the optional extra: pip install -e ".[playground]"), with a prior synthesized from the
# simulator itself (corerl_jax.priors.from_sim): LQR on the jacfwd linearization of a crude
# model (masses and lengths 60% too large, the paper's cartpole error), checked on the true
# simulator from the task's initial distribution before anything compiles.
# CPU-sized like configs/cartpole_ddpg_cpu.yaml (the paper's grid, 64-64 networks) with:
# - 200-step episodes instead of dm_control's 1000 (2 s of simulated time at dt = 0.01 s);
# - 200 episodes (40k steps per run: about 8 minutes for the 42 runs on 2 cores);
# - OU noise scaled to the [-1, 1] action (0.03 = 0.3 N of the 10 N motor, the cartpole's).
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
