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
``corerl_jax/stability.py`` module's names, unchanged, plus the robust ones).
"""

from corerl_jax.stability.cli import main
from corerl_jax.stability.common import DEFAULT_BOX, DEFAULT_LAMS, STATE_NAMES
from corerl_jax.stability.figures import (
    certificate_on_data,
    plot_certified_sets,
    plot_stability,
    plot_sweep,
    replay_rows,
    stability_summary,
    visited_states,
)
from corerl_jax.stability.model_error import (
    ModelErrorEstimate,
    cartpole_model_error,
    estimate_sup_norm,
    model_error_fn,
    prior_trajectory_model_error,
)
from corerl_jax.stability.paper import (
    StabilityConstants,
    StabilityResult,
    c_pi_from_action_bounds,
    cartpole_design,
    cartpole_stability,
    continuous_level,
    continuous_radius,
    coordinate_bounds,
    deviation_bound,
    discrete_radius,
    hinf_q_tilde,
    invariant_level,
    lyapunov_difference,
    stability_constants,
    stability_region,
)
from corerl_jax.stability.robust import RobustCertificate, RobustResult, cartpole_robust
from corerl_jax.stability.zonotope import CellSet, ZonotopeCertificate, certify_cells

__all__ = [
    "DEFAULT_BOX",
    "DEFAULT_LAMS",
    "STATE_NAMES",
    "CellSet",
    "ModelErrorEstimate",
    "RobustCertificate",
    "RobustResult",
    "StabilityConstants",
    "StabilityResult",
    "ZonotopeCertificate",
    "c_pi_from_action_bounds",
    "cartpole_design",
    "cartpole_model_error",
    "cartpole_robust",
    "cartpole_stability",
    "certificate_on_data",
    "certify_cells",
    "continuous_level",
    "continuous_radius",
    "coordinate_bounds",
    "deviation_bound",
    "discrete_radius",
    "estimate_sup_norm",
    "hinf_q_tilde",
    "invariant_level",
    "lyapunov_difference",
    "main",
    "model_error_fn",
    "plot_certified_sets",
    "plot_stability",
    "plot_sweep",
    "prior_trajectory_model_error",
    "replay_rows",
    "stability_constants",
    "stability_region",
    "stability_summary",
    "visited_states",
]
