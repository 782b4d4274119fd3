"""The certified rule's floor: the smallest λ whose robust invariant set fits the safe set.

``certified_floor(cfg, ladder, safe)`` builds the config's env and prior as the sweep does
(:func:`~corerl_jax.stability.from_config.load_system`), certifies each λ of ``ladder`` in
increasing order (:func:`~corerl_jax.stability.cells.certify_system`) and returns the first
whose set, as the box ``x* ± state_bound``, lies inside the safe set; None where none does.
The safe set is the env's non-terminal region (an env's ``safe_region``, ``{coordinate:
(low, high)}``, where it has one; the paper's cartpole never terminates, so all of its
state space), narrowed by ``safe`` (``((coordinate, low, high), ...)``).

Raises :class:`~corerl_jax.config.ConfigError` in one line where the env and prior have no
certificate (a prior that is no linear state feedback: bang-bang, PID).
"""

from __future__ import annotations

import numpy as np

from corerl_jax.config import ConfigError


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


def certified_floor(cfg, ladder, safe=()) -> float | None:
    """The smallest λ of ``ladder`` certified with its set inside the safe set, or None."""
    from corerl_jax import extend
    from corerl_jax.stability.cells import certify_system
    from corerl_jax.stability.from_config import load_system

    try:
        _, _, sys_ = load_system(cfg)
    except ValueError as e:
        raise ConfigError(f"mixing.certified: no robust certificate for env {cfg.env.name!r}"
                          f" with prior {cfg.prior.kind!r}: {str(e).splitlines()[0]}") from None
    env = extend.make_env(cfg.env.name, cfg.env.params)
    low, high = safe_box(env, sys_.n, safe)
    for lam in sorted(float(x) for x in ladder):
        cert = certify_system(sys_, lam)
        if not cert.certified:
            continue
        b = np.asarray(cert.bounds, float)
        if np.all(sys_.x_eq - b >= low) and np.all(sys_.x_eq + b <= high):
            return lam
    return None
