"""Stability of the CORE-RL mixed policy: the paper's Theorem 2 and a robust certificate that
holds for the true plant, on the cartpole and on any env with a linear prior.

* :mod:`~corerl_jax.stability.paper`: Theorem 2 as the paper states it (continuous-time
  formula) and its discrete-time counterpart, kept for comparison (vacuous for this prior);
* :mod:`~corerl_jax.stability.model_error`: the model-error bound C_D those need;
* :mod:`~corerl_jax.stability.lpv`: the cartpole's plant family in exact quasi-LPV form
  (imported by both certificates below);
* :mod:`~corerl_jax.stability.zonotope`: per-cell peak-to-peak invariant sets for the
  plants between the crude model and the true cartpole (the headline certificate);
* :mod:`~corerl_jax.stability.robust`: ``cartpole_robust`` (both certificates) and one LMI
  invariant ellipsoid for the whole family, with saturation and a bounded learner;
* :mod:`~corerl_jax.stability.adversary`: a JAX adversary on the nonlinear simulator;
* your own system (``--config``): :mod:`~corerl_jax.stability.system` (the plant family,
  linearization and sampled remainders from any env's simulator),
  :mod:`~corerl_jax.stability.cells` (its per-cell sets),
  :mod:`~corerl_jax.stability.sim_adversary` (the adversary for any env) and
  :mod:`~corerl_jax.stability.from_config` (a sweep config's env and prior);
* :mod:`~corerl_jax.stability.figures`: Fig. 4 and sweep summaries;
* :mod:`~corerl_jax.stability.cli`: ``python -m corerl_jax.stability``.

See ``docs/stability.md``. The names below are the package's public API (the former
``corerl_jax/stability.py`` module's names, unchanged, plus the robust ones). Importing the
package imports no jax: each name loads its module on first use, so that ``python -m
corerl_jax.stability`` can set XLA's log level before jax starts (``__main__``).
"""

from __future__ import annotations

import importlib

# public name -> the submodule that defines it
_MODULES = {
    "main": "cli",
    "DEFAULT_BOX": "common",
    "DEFAULT_LAMS": "common",
    "STATE_NAMES": "common",
    "certificate_on_data": "figures",
    "plot_certified_sets": "figures",
    "plot_stability": "figures",
    "plot_sweep": "figures",
    "replay_rows": "figures",
    "stability_summary": "figures",
    "visited_states": "figures",
    "ModelErrorEstimate": "model_error",
    "cartpole_model_error": "model_error",
    "estimate_sup_norm": "model_error",
    "model_error_fn": "model_error",
    "prior_trajectory_model_error": "model_error",
    "StabilityConstants": "paper",
    "StabilityResult": "paper",
    "c_pi_from_action_bounds": "paper",
    "cartpole_design": "paper",
    "cartpole_stability": "paper",
    "continuous_level": "paper",
    "continuous_radius": "paper",
    "coordinate_bounds": "paper",
    "deviation_bound": "paper",
    "discrete_radius": "paper",
    "hinf_q_tilde": "paper",
    "invariant_level": "paper",
    "lyapunov_difference": "paper",
    "stability_constants": "paper",
    "stability_region": "paper",
    "RobustCertificate": "robust",
    "RobustResult": "robust",
    "cartpole_robust": "robust",
    "CellSet": "zonotope",
    "ZonotopeCertificate": "zonotope",
    "certify_cells": "zonotope",
}

__all__ = sorted(_MODULES)


def __getattr__(name: str):
    if name in _MODULES:
        value = getattr(importlib.import_module(f"{__name__}.{_MODULES[name]}"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
