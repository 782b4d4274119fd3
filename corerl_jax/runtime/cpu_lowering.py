""":func:`envs_jax.xla_cpu.unrolled_threefry` by the stable path that
``benchmarks/speed/ab_chunk.py`` imports from every revision it compares."""

from envs_jax.xla_cpu import unrolled_threefry

__all__ = ["unrolled_threefry"]
