# The docs/extending.md pendulum (tests/byo_system.py) with a prior synthesized from its own
# simulator (LQR on a crude model, masses and lengths 30 % too large): the user's system
# of `python -m corerl_jax.stability --config ... --method robust` (tests, docs/stability.md).
algo: ddpg
env:
  name: tests.byo_system:TorquePendulum
prior:
  kind: lqr_from_sim
  options: {model_error: 0.3}
sweep:
  seeds: 2
  lams: [0, 4]
  episodes: 6
  chunk_episodes: 1
  eval_every: 2
ddpg:
  hidden: [16, 16]
  buffer_size: 1000
  batch_size: 16
mixing:
  warmup_episodes: 2
