# A prior that saturates below the motor: the cartpole's H-infinity gain (designed on the
# crude model, masses and lengths 60 % too large) clipped at +-2 N, on a cartpole whose
# motor gives +-5 N (tests/narrow_prior.py). The learner acts within the env's +-5 N: the
# system of `python -m corerl_jax.stability --config ...` in tests and
# benchmarks/reports/stability_systems.md.
algo: ddpg
env:
  name: cartpole
  params: {force_mag: 5.0}
prior:
  kind: tests.narrow_prior:narrow_hinf
  options: {u_max: 2.0, model_error: 0.6}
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
