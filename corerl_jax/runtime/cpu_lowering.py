"""The corerl_jax name of :func:`envs_jax.xla_cpu.unrolled_threefry` (every XLA:CPU
workaround lives in :mod:`envs_jax.xla_cpu`); ``benchmarks/speed/ab_chunk.py`` imports it by
this path from every revision it compares."""

from envs_jax.xla_cpu import unrolled_threefry

__all__ = ["unrolled_threefry"]
