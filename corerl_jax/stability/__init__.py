"""Stability of the CORE-RL mixed policy: the paper's Theorem 2 and a robust certificate that
holds for the true plant, on the cartpole and on any env with a linear prior.

``paper`` holds Theorem 2 and its discrete counterpart (vacuous for this prior) with
``model_error``'s bound C_D; ``zonotope`` (per-cell sets, the headline) and ``robust`` (one
LMI ellipsoid, ``cartpole_robust``) certify the cartpole's plant family (``lpv``), which
``adversary`` attacks; ``system``, ``cells``, ``sim_adversary`` and ``from_config`` do the
same for a config's own env (``--config``); ``figures`` draws Fig. 4; ``cli`` is ``python -m
corerl_jax.stability``. Guide: docs/stability.md. The public names (``__all__``) load
their module on first use, so that ``__main__`` sets XLA's log level before jax starts.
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
