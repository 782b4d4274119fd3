"""The certified rule's floor: the smallest λ whose robust invariant set fits the safe set.

``certified_floor(cfg, ladder, safe)`` builds the config's env and prior as the sweep does
(:func:`~corerl_jax.stability.from_config.load_system`), certifies each λ of ``ladder`` in
increasing order (:func:`~corerl_jax.stability.cells.certify_system`) and returns the first
whose set, as the box ``x* ± state_bound``, lies inside the safe set; None where none does.
The safe set is the env's non-terminal region (an env's ``safe_region``, ``{coordinate:
(low, high)}``, where it has one; the paper's cartpole never terminates, so all of its
state space), narrowed by ``safe`` (``((coordinate, low, high), ...)``).

``certified_region(cfg, lam, safe)`` is the certified set of ``lam`` for the true plant
(the cell holding plant 0 of the family) and the safe box as data, and :func:`inside` its
membership test, a pure jnp function the learners evaluate at every step (the share of
steps inside each set). The certified set there is a polytope inside the cell's zonotope
(:meth:`~corerl_jax.stability.zonotope.CellSet.facets`): a state it holds is certified, and
the few states between it and the zonotope's boundary count as outside (a lower bound).

Raises :class:`~corerl_jax.config.ConfigError` in one line where the env and prior have no
certificate (a prior that is no linear state feedback: bang-bang, PID).
"""

from __future__ import annotations

import numpy as np

from corerl_jax.config import ConfigError
from corerl_jax.learners.region import Region, inside  # noqa: F401  (the sets as data)


def safe_box(env, n: int, safe=()) -> tuple[np.ndarray, np.ndarray]:
    """``(low [n], high [n])`` of the safe set: the env's ``safe_region`` (default: all of
    the state space), each ``safe`` bound narrowing it."""
    low, high = np.full(n, -np.inf), np.full(n, np.inf)
    for i, (lo, hi) in dict(getattr(env, "safe_region", {}) or {}).items():
        low[int(i)], high[int(i)] = lo, hi
    for i, lo, hi in safe:
        if not 0 <= int(i) < n:
            raise ConfigError(f"mixing.certified.safe: coordinate {i} is outside the state"
                              f" (size {n})")
        low[int(i)], high[int(i)] = max(low[int(i)], lo), min(high[int(i)], hi)
    return low, high


REGION_VERTICES = 300  # support points of the polytope: ~2k facets on the cartpole


def _system(cfg):
    from corerl_jax import extend
    from corerl_jax.stability.from_config import load_system

    try:
        _, _, sys_ = load_system(cfg)
    except ValueError as e:
        raise ConfigError(f"mixing.certified: no robust certificate for env {cfg.env.name!r}"
                          f" with prior {cfg.prior.kind!r}: {str(e).splitlines()[0]}") from None
    return sys_, extend.make_env(cfg.env.name, cfg.env.params)


_CERTS: dict = {}  # (env, prior, lam) -> certificate: the floor and its region certify once


def _certificate(cfg, sys_, lam: float):
    from corerl_jax.stability.cells import certify_system

    key = (repr(cfg.env), repr(cfg.prior), float(lam))
    if key not in _CERTS:
        _CERTS[key] = certify_system(sys_, float(lam))
    return _CERTS[key]


def certified_region(cfg, lam: float, safe=()) -> Region:
    """The :class:`Region` of ``lam`` (the certified floor) for the config's env and prior;
    a one-line ``ConfigError`` where ``lam`` is not certified."""
    sys_, env = _system(cfg)
    cert = _certificate(cfg, sys_, lam)
    if not cert.certified:
        raise ConfigError(f"mixing.certified: lambda = {lam:g} is not certified for env"
                          f" {cfg.env.name!r} with prior {cfg.prior.kind!r}: {cert.reason}")
    normals, offsets = cert.cell_of(0.0).facets(REGION_VERTICES)
    low, high = safe_box(env, sys_.n, safe)
    return Region(float(lam), np.asarray(sys_.x_eq, np.float64), normals, offsets, low, high)


def certified_floor(cfg, ladder, safe=()) -> float | None:
    """The smallest λ of ``ladder`` certified with its set inside the safe set, or None."""
    sys_, env = _system(cfg)
    low, high = safe_box(env, sys_.n, safe)
    for lam in sorted(float(x) for x in ladder):
        cert = _certificate(cfg, sys_, lam)
        if not cert.certified:
            continue
        b = np.asarray(cert.bounds, float)
        if np.all(sys_.x_eq - b >= low) and np.all(sys_.x_eq + b <= high):
            return lam
    return None
