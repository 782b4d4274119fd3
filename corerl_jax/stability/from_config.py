"""The robust certificate of a sweep config's own env and prior (``--config``).

``python -m corerl_jax.stability --config CONFIG --lams 2,4,16 --json`` builds the env and
prior as the sweep does (``extend.make_env``, ``extend.make_prior``), reads the prior as a
linear state feedback (``priors.feedback``), takes the plant family from the model error it
was designed with (``prior.options`` or ``LinearFeedback.model_error``), and runs
``stability.cells`` per lambda, then ``stability.sim_adversary`` on all at once.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from corerl_jax.priors import feedback as feedback_lib
from corerl_jax.stability import sim_adversary
from corerl_jax.stability.cells import DEFAULT_CELLS, certify_system
from corerl_jax.stability.system import SimSystem, sim_system

__all__ = ["UNCERTIFIED_HORIZON", "design_model_error", "load_system", "run_system"]

UNCERTIFIED_HORIZON = 300  # the reach's steps at a lambda without a certificate

# The prior kinds whose options name the design model's error, and their defaults.
_DEFAULT_ERROR = {"lqr_from_sim": "from_sim", "hinf_from_sim": "from_sim", "hinf": "cartpole",
                  "lqr": "cartpole"}


def design_model_error(kind: str, options: dict, fb) -> tuple[float, float]:
    """``(mass_error, length_error)`` of the model the prior was designed on."""
    if kind in _DEFAULT_ERROR:
        from corerl_jax.priors import cartpole, from_sim

        default = (from_sim if _DEFAULT_ERROR[kind] == "from_sim" else cartpole
                   ).DEFAULT_MODEL_ERROR
        me = float(options.get("model_error", default))
        mass, length = options.get("mass_error"), options.get("length_error")
        return (me if mass is None else float(mass), me if length is None else float(length))
    return fb.model_error if fb.model_error is not None else (0.0, 0.0)


def load_system(config) -> tuple[Any, Any, SimSystem]:
    """``(cfg, prior, SimSystem)`` of a config (a path or a ``config.Config``); refusals
    are ``ValueError`` subclasses with one line (``ConfigError`` for the config itself)."""
    from corerl_jax import config as config_lib
    from corerl_jax import extend

    cfg = config_lib.load(config) if not isinstance(config, config_lib.Config) else config
    env = extend.make_env(cfg.env.name, cfg.env.params)
    prior = extend.make_prior(cfg.env.name, env, cfg.prior.kind, cfg.prior.options)
    fb = feedback_lib.linear_feedback(prior)
    mass, length = design_model_error(cfg.prior.kind, cfg.prior.options, fb)
    return cfg, prior, sim_system(env, fb, mass_error=mass, length_error=length)


def finite(obj):
    """``obj`` with every non-finite float (a diverged reach) as None: strict JSON."""
    if isinstance(obj, dict):
        return {k: finite(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [finite(v) for v in obj]
    if isinstance(obj, float) and not np.isfinite(obj):
        return None
    return obj


def _lam_json(sys_, cert, rep, att, seconds) -> dict[str, Any]:
    sb = cert.state_bound
    reach = None if rep is None else rep["reach"]
    return {
        "lam": cert.lam, "certified": cert.certified,
        "kind": cert.kind if cert.certified else None, "state_bound": sb,
        "sets": cert.sets_json(), "reach": reach,
        "reach_per_plant": None if rep is None else rep["reach_per_plant"],
        "reach_horizon": None if rep is None else rep["reach_horizon"],
        "bound_over_reach": None if sb is None or reach is None else
        [float(b / r) if r > 0 else None for b, r in zip(sb, reach, strict=True)],
        "adversary": att, "broken": None if att is None else att["broken"],
        "reason": cert.reason or None, "seconds": seconds,
    }


def run_system(config, lams, *, adversary: bool = True, n_cells: int = DEFAULT_CELLS,
               seed: int = 0) -> dict[str, Any]:
    """The CLI's JSON object for a config: the system, then per lambda the certificate and
    the adversary's reach and attack."""
    t0 = time.perf_counter()
    cfg, prior, sys_ = load_system(config)
    t_build = time.perf_counter() - t0
    certs = [certify_system(sys_, float(lam), n_cells=n_cells, seed=seed) for lam in lams]
    t1 = time.perf_counter()
    reps: list = [None] * len(certs)
    atts: list = [None] * len(certs)
    if adversary:  # every lambda in one batch: one compile and one call of each search
        live = [k for k, c in enumerate(certs) if c.lam > 0]
        if live:
            horizon = max(sim_adversary.reach_horizon(certs[k]) if certs[k].certified
                          else UNCERTIFIED_HORIZON for k in live)
            for k, rep in zip(live, sim_adversary.reach_many(
                    sys_, prior, [certs[k].lam for k in live],
                    [certs[k].bounds for k in live], horizon=horizon, seed=seed),
                    strict=True):
                reps[k] = rep
        certified = [k for k in live if certs[k].certified]
        if certified:
            for k, att in zip(certified, sim_adversary.attack_many(
                    [certs[k] for k in certified], sys_, prior, seed=seed), strict=True):
                atts[k] = att
    t_adv = time.perf_counter() - t1
    per = [finite(_lam_json(sys_, c, r, a, c.seconds))
           for c, r, a in zip(certs, reps, atts, strict=True)]
    fb = sys_.feedback
    return {
        "method": "robust", "env": cfg.env.name, "prior": cfg.prior.kind,
        "state_names": list(sys_.names),
        "equilibrium": {"state": sys_.x_eq.tolist(), "action": sys_.u_eq.tolist(),
                        "residual": sys_.residual},
        "K_state": sys_.K.tolist(), "learner_low": sys_.learner_low.tolist(),
        "learner_high": sys_.learner_high.tolist(), "prior_low": fb.low.tolist(),
        "prior_high": fb.high.tolist(), "mass_error": sys_.mass_error,
        "length_error": sys_.length_error, "n_cells": int(n_cells) if sys_.segment else 1,
        "lams": [float(v) for v in lams], "seconds_build": t_build,
        "seconds_adversary": t_adv,
        "seconds": time.perf_counter() - t0, "per_lam": per,
        "certified": [p["certified"] for p in per],
        "state_bound": [p["state_bound"] for p in per],
        "assumption": "the remainder bounds are the largest values on samples (every box"
                      " vertex and uniform points, the cells' end and middle plants),"
                      " re-checked on twice as many; docs/stability.md",
    }


def print_table(res: dict[str, Any]) -> None:
    """The JSON object as a short table (``--config`` without ``--json``)."""
    print(f"{res['env']}, prior {res['prior']}: x* = {np.round(res['equilibrium']['state'], 6)}"
          f", plants true .. design model (mass x {1 + res['mass_error']:g}, length x"
          f" {1 + res['length_error']:g}), {res['n_cells']} cells, {res['seconds']:.1f} s")
    def box(lo, hi):
        return " x ".join(f"[{a:g}, {b:g}]" for a, b in zip(lo, hi, strict=True))

    print(f"learner within the env's action bounds {box(res['learner_low'], res['learner_high'])},"
          f" prior saturating at {box(res['prior_low'], res['prior_high'])}")
    names = res["state_names"]
    print(f"{'lam':>6s} {'certified':>9s}  " + "  ".join(f"|{n}|<= (reach)".rjust(22)
                                                    for n in names))
    for p in res["per_lam"]:
        sb, rc = p["state_bound"] or [None] * len(names), p["reach"] or [None] * len(names)
        cols = [("-" if b is None else f"{b:.4g}") + " (" + ("-" if r is None else f"{r:.4g}")
                + ")" for b, r in zip(sb, rc, strict=True)]
        print(f"{p['lam']:6g} {'yes' if p['certified'] else 'no':>9s}  "
              + "  ".join(c.rjust(22) for c in cols))
        if not p["certified"]:
            print(f"{'':>18s}not certified: {p['reason']}")
