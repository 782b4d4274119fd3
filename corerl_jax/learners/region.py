"""A certified set and a safe set as data, and the pure test the learners' episode
accumulators run on every step (:mod:`corerl_jax.stability.floor` builds the sets).

Only arrays and jnp: no stability code is traced, and the learners import nothing above them.
"""

from __future__ import annotations

import dataclasses

import jax.numpy as jnp
import numpy as np


@dataclasses.dataclass(frozen=True, eq=False)
class Region:
    """The certified set of ``lam`` and the safe set as data: ``x_eq [n]``, ``normals [F,
    n]`` and ``offsets [F]`` (``normals @ (x - x_eq) <= offsets``), ``low``/``high [n]``
    of the safe box (``±inf`` where unbounded)."""

    lam: float
    x_eq: np.ndarray
    normals: np.ndarray
    offsets: np.ndarray
    low: np.ndarray
    high: np.ndarray


def inside(region: Region, x) -> tuple:
    """``(in the certified set, in the safe set)`` of a physical state ``x [n]`` (bool
    scalars; pure jnp, vmappable)."""
    x = jnp.asarray(x, jnp.float32)
    d = x - jnp.asarray(region.x_eq, jnp.float32)
    proj = jnp.matmul(jnp.asarray(region.normals, jnp.float32), d, precision="highest")
    in_cert = jnp.all(proj <= jnp.asarray(region.offsets, jnp.float32))
    in_safe = jnp.all((x >= jnp.asarray(region.low, jnp.float32))
                      & (x <= jnp.asarray(region.high, jnp.float32)))
    return in_cert, in_safe
