"""Measure the cartpole control priors and print the markdown tables of docs/priors.md.

    python benchmarks/studies/prior_table.py            # about 3 minutes on 2 CPU cores
    python benchmarks/studies/prior_table.py --step 1 --lo 0 --hi 1 --out DIR  # DIR/prior_table.md

Per prior (defaults of ``corerl_jax.priors.cartpole``): gain, gamma, episode return of the prior
alone on the TRUE cartpole over 1000 initial states of the standard distribution
(``jax.random.split(jax.random.key(0), 1000)``), the ``check_stabilizes`` numbers, and
the interval of model error over which the prior still stabilizes the true cartpole from
every theta0 in [-0.5, 0.5] (grid of ``check_stabilizes``), scanning the common factor
``model_error``, and the mass and length errors alone.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

if __name__ == "__main__":  # run as a file: import `benchmarks` from the repo root
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import jax
import numpy as np

from benchmarks import common
from corerl_jax.priors import cartpole as pr
from corerl_jax.priors import linear as lin
from envs_jax import cartpole as cp


def _ok(kind: str, **kw) -> bool:
    try:
        prior = pr.cartpole_prior(kind, **kw)
    except (ValueError, RuntimeError):  # no admissible design on this crude model
        return False
    return pr.check_stabilizes(prior).ok


def _interval(grid: np.ndarray, ok: np.ndarray, default: float) -> str:
    """The run of ``ok`` grid points that contains ``default``, as ``[lo, hi]``."""
    i = int(np.argmin(np.abs(grid - default)))
    if not ok[i]:
        return "default fails"
    lo = i
    while lo > 0 and ok[lo - 1]:
        lo -= 1
    hi = i
    while hi < len(grid) - 1 and ok[hi + 1]:
        hi += 1
    left = f"<= {grid[lo]:+.2f}" if lo == 0 else f"{grid[lo]:+.2f}"
    right = f">= {grid[hi]:+.2f}" if hi == len(grid) - 1 else f"{grid[hi]:+.2f}"
    extra = " (+ other points)" if ok.sum() > hi - lo + 1 else ""
    return f"[{left}, {right}]{extra}"


def _returns(prior: lin.LinearPrior, x0s) -> str:
    r = np.asarray(pr.evaluate_prior(prior, cp.Params(), x0s))
    return f"{r.mean():.0f} ± {r.std():.0f}"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--step", type=float, default=0.05, help="grid step of the scans")
    ap.add_argument("--lo", type=float, default=-0.9)
    ap.add_argument("--hi", type=float, default=3.0)
    ap.add_argument("--out", type=Path, help="also write what is printed to OUT/prior_table.md")
    args = ap.parse_args(argv)
    with common.tee(args.out, "prior_table.md"):
        tables(args)


def tables(args) -> None:
    grid = np.round(np.arange(args.lo, args.hi + 1e-9, args.step), 4)
    x0s = jax.vmap(cp.sample_initial_state)(jax.random.split(jax.random.key(0), 1000))
    e0 = pr.DEFAULT_MODEL_ERROR

    design = pr.cartpole_hinf_design()
    priors = {"hinf": pr.cartpole_prior("hinf"), "lqr": pr.cartpole_prior("lqr")}
    print(
        f"Defaults: model_error = {e0:+.2f} (crude masses and half-length x{1 + e0:g}), "
        f"state_weight = {pr.DEFAULT_STATE_WEIGHT}, control_weight = "
        f"{pr.DEFAULT_CONTROL_WEIGHT}, B1 = B2 (input disturbance), "
        f"gamma_margin = {pr.DEFAULT_GAMMA_MARGIN}.\n"
    )
    print(
        "| prior | K (u = +K s) | gamma (gamma_min) | return, 1000 x0 | max abs theta_100 "
        "| max abs x | rho true | model_error range | mass_error range | length_error range |"
    )
    print("|---|---|---|---|---|---|---|---|---|---|")
    for kind, prior in priors.items():
        rep = pr.check_stabilizes(prior)
        ranges = []
        for field in ("model_error", "mass_error", "length_error"):
            ok = np.array(
                [
                    _ok(kind, **({"model_error": e} if field == "model_error" else {field: e}))
                    for e in grid
                ]
            )
            default = e0
            ranges.append(_interval(grid, ok, default))
        gam = f"{design.gamma:.4f} ({design.gamma_min:.4f})" if kind == "hinf" else "-"
        K = np.array2string(np.asarray(prior.K)[0], precision=2, separator=", ")
        print(
            f"| {kind} | {K} | {gam} | {_returns(prior, x0s)} | {rep.max_abs_theta_end:.3f} "
            f"| {rep.max_abs_x:.2f} | {rep.closed_loop_radius:.4f} | " + " | ".join(ranges) + " |"
        )

    # Reference designs on other crude models (not defaults).
    rows = {
        "LQR, true model (model_error 0)": pr.cartpole_prior("lqr", 0.0),
        "H-inf, true model (model_error 0)": pr.cartpole_prior("hinf", 0.0),
        "LQR, MATLAB halved model (-0.5)": pr.cartpole_prior("lqr", -0.5),
        "H-inf B1 = B2, MATLAB halved model (-0.5)": pr.cartpole_prior("hinf", -0.5),
        "H-inf B1 = 0.001 ones (MATLAB's), halved model (-0.5)": pr.cartpole_prior(
            "hinf", -0.5, disturbance="matlab"
        ),
        "H-inf B1 = 0.001 ones, default model (+0.6)": pr.cartpole_prior(
            "hinf", disturbance="matlab"
        ),
    }
    py = cp.make_params(gravity=10.0, masspole=0.2, masscart=2.0, length=0.05)
    A, B = pr.cartpole_linear_model(py)
    rows["LQR, authors' Python model (g 10, m 0.2/2.2, l 0.05)"] = lin.make_linear_prior(
        lin.lqr_gain(A, B, np.eye(4), np.eye(1)), 10.0
    )
    print(
        "\n| design (reference) | K (u = +K s) | stabilizes | rho true | max abs theta_100 "
        "| return, 1000 x0 |"
    )
    print("|---|---|---|---|---|---|")
    for name, prior in rows.items():
        rep = pr.check_stabilizes(prior)
        K = np.array2string(np.asarray(prior.K)[0], precision=2, separator=", ")
        th = f"{rep.max_abs_theta_end:.3f}" if rep.max_abs_theta_end < 10 else "diverges"
        print(
            f"| {name} | {K} | {'yes' if rep.ok else 'no'} | {rep.closed_loop_radius:.4f} "
            f"| {th} | {_returns(prior, x0s)} |"
        )


if __name__ == "__main__":
    main()
