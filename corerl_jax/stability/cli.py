"""``python -m corerl_jax.stability``: the paper's Theorem-2 region or the robust certificate."""

from __future__ import annotations

import argparse
import json
import math
from collections.abc import Sequence

from corerl_jax.stability.common import DEFAULT_LAMS, DEFAULT_SAMPLES, DEFAULT_SEED, DEFAULT_STARTS
from corerl_jax.stability.paper import StabilityResult, cartpole_stability

METHODS = ("paper", "robust")


def _parse_lams(text: str) -> list[float]:
    parts = [p.strip() for p in str(text).split(",")]
    if not parts or any(p == "" for p in parts):
        raise ValueError(f"expected a comma-separated list of numbers, got {text!r}")
    out = []
    for p in parts:
        try:
            v = float(p)
        except ValueError:
            raise ValueError(f"{p!r} is not a number") from None
        if not math.isfinite(v) or v < 0:
            raise ValueError(f"every lambda must be finite and >= 0, got {p!r}")
        out.append(v)
    return out


def _build_parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="python -m corerl_jax.stability",
        description="Stability of the CORE-RL mixed policy for the cartpole H-infinity prior: "
                    "the paper's Theorem-2 region S_st (--method paper, with a discrete-time "
                    "counterpart) or a robust LMI invariant set for the plants between the "
                    "crude model and the true cartpole, attacked by an adversary "
                    "(--method robust); with --config, the robust certificate of a sweep "
                    "config's own env and linear prior.")
    ap.add_argument("--method", default=None, help="'paper' (default) or 'robust'; with"
                    " --config only 'robust' (the default there)")
    ap.add_argument("--plants", default="segment", help="robust: 'segment' (true to crude "
                    "model, default) or 'true' (the true cartpole only)")
    ap.add_argument("--no-adversary", action="store_true",
                    help="robust: skip the adversary (theta_adversarial is null)")
    ap.add_argument("--config", default=None, help="a sweep config (YAML); its env and prior"
                    " (registered names or import paths) are certified by the robust method"
                    " instead of the cartpole's, for any linear state-feedback prior, against"
                    " a learner within the env's action bounds (corerl_jax/priors/"
                    "feedback.py; docs/stability.md)")
    ap.add_argument("--cells", type=int, default=None, help="--config: cells of the plant"
                    " family (default 8)")
    ap.add_argument("--env", default="cartpole", help="only 'cartpole' (else use --config)")
    ap.add_argument("--prior", default="hinf", help="only 'hinf' (needs P and gamma)")
    ap.add_argument("--lams", default=",".join(f"{v:g}" for v in DEFAULT_LAMS),
                    help="comma-separated lambdas >= 0 (default %(default)s)")
    ap.add_argument("--c-pi", default=None, help="bound on |u_rl - u_prior| (default: "
                    "2 * force_mag = 20 from the action bounds)")
    ap.add_argument("--samples", type=int, default=DEFAULT_SAMPLES,
                    help="random points for C_D (default %(default)s)")
    ap.add_argument("--starts", type=int, default=DEFAULT_STARTS,
                    help="gradient-ascent starts for C_D (default %(default)s)")
    ap.add_argument("--seed", type=int, default=DEFAULT_SEED, help="default %(default)s")
    ap.add_argument("--no-compile-cache", action="store_true", help="compile everything"
                    " afresh (XLA's persistent cache, as the sweep's; also"
                    " CORERL_JAX_NO_COMPILE_CACHE=1)")
    ap.add_argument("--json", action="store_true", help="print one JSON object (robust: per "
                    "lambda, in the order of --lams, certified, theta_bound, x_bound, sets "
                    "({P, level}: {s : s'Ps <= level}, state order x, x_dot, theta, "
                    "theta_dot), theta_adversarial (from the set's boundary); per_lam adds "
                    "the adversary's reach from the origin with one plant and with the plant "
                    "switching, and the bound's ratio to each)")
    return ap


def _print_table(res: StabilityResult) -> None:
    c, me = res.constants, res.model_error
    print(f"cartpole, H-infinity prior: gamma = {c.gamma:.6g}, C_pi = {c.C_pi:g}, "
          f"u_max = {c.u_max:g}, box |s| <= {res.box}")
    if me is not None:
        for name in me.names:
            k = me.names.index(name)
            print(f"  {name:8s} = {me.bound[k]:.6g}  (sampled {me.sampled[k]:.6g}, "
                  f"ascent {me.ascent[k]:.6g})")
    if res.trajectory_d is not None:
        t = res.trajectory_d
        print(f"  |d| along prior episodes: max {t['max']:.4g}, median {t['median']:.4g} "
              f"(C_D / max = {c.C_D / t['max']:.3g}, C_D / median = {c.C_D / t['median']:.3g})")
    print(f"  sigma_m = {c.sigma_m:.6g}, ||P|| = {c.P_norm:.6g}, ||P B2|| = {c.PB2_norm:.6g}, "
          f"||P A_cl|| = {c.PAcl_norm:.6g}, ||A_cl' P B2|| = {c.AclTPB2_norm:.6g}")
    print(f"  ||B2|| = {c.B2_norm:.6g}, ||P^1/2 B2|| = {c.P_sqrt_B2_norm:.6g}, "
          f"rho_P = {c.rho_P:.8g}, q_min = {c.q_min:.6g}")
    head = ("lam", "r_discrete", "r_simple", "r_paper", "|theta|<=", "|x|<=",
            "|theta|<= (paper)", "|x|<= (paper)")
    print("  ".join(f"{h:>17s}" for h in head))
    for i in range(res.lams.size):
        row = (res.lams.flat[i], res.radius.flat[i], res.radius_simple.flat[i],
               res.radius_continuous.flat[i], res.theta_bound.flat[i], res.x_bound.flat[i],
               res.theta_bound_continuous.flat[i], res.x_bound_continuous.flat[i])
        print("  ".join(f"{v:17.6g}" for v in row))


def _print_robust(res) -> None:
    print(f"cartpole, H-infinity prior, robust certificates: plants {res.plants!r} "
          f"(model error 0..{res.model_error:g}), u_max = {res.u_max:g} N; "
          f"{res.cells_seconds:.1f} s for the per-cell sets, {res.seconds:.1f} s for the LMIs")
    head = ("lam", "certified", "kind", "|theta|<=", "|x|<=", "adv |theta|", "adv gauge",
            "reach |theta|", "reach switch", "ellipsoid", "ell. |th|<=")
    print("  ".join(f"{h:>13s}" for h in head))

    def f(v):
        return "-" if v is None else f"{v:.4g}"

    for i, e in enumerate(res.certificates):
        c = res.primary(i)
        a = None if res.adversary is None else res.adversary[i]
        kind = ("-" if not c.certified else
                f"{len(c.cells)} cell{'s' * (len(c.cells) != 1)}" if c is not e
                else "ellipsoid")
        row = (f"{e.lam:g}", "yes" if c.certified else "no", kind, f(c.theta_bound),
               f(c.x_bound), f(a and a["theta_max"]), f(a and a["level_ratio_max"]),
               f(a and a["theta_reachable"]), f(a and a["theta_reachable_switching"]),
               "yes" if e.certified else "no", f(e.theta_bound))
        print("  ".join(f"{v:>13s}" for v in row))
        if not c.certified:
            cell = res.cells[i] if res.cells is not None else None
            why = "; ".join(r for r in ((cell.reason if cell else ""), e.reason) if r)
            print(f"{'':>15s}not certified: {why}")


def run_robust(lams, plants: str = "segment", adversary: bool = True):
    """The robust certificates at ``lams`` with the adversaries' reports: ``attack_cells``
    on a per-cell certificate, ``attack`` on an ellipsoid (also as
    ``ellipsoid_adversary`` where both exist), and the reach alone where none exists."""
    import dataclasses

    from corerl_jax.stability import adversary as adv_lib
    from corerl_jax.stability.robust import cartpole_robust

    res = cartpole_robust(lams, plants=plants)
    if not adversary:
        return res
    reports, ell_reports = [], []
    for i, e in enumerate(res.certificates):
        c = res.primary(i)
        ell = None
        if c.certified and c is not e:
            rep = adv_lib.attack_cells(c, res.K, res.u_max, c.lam, res.model_error)
            if e.certified:
                ell = adv_lib.attack(e.P, e.level, res.K, res.u_max, e.lam,
                                     model_error=res.model_error, with_reach=False)
                ell.update({k: rep[k] for k in rep if k.startswith(("theta_reach", "x_reach"))
                            or k in ("per_plant", "worst_plant", "reach_horizon")})
        elif c.certified:
            rep = adv_lib.attack(c.P, c.level, res.K, res.u_max, c.lam,
                                 model_error=res.model_error)
            ell = rep
        elif e.lam > 0:  # no set to attack, but the reach bounds any set from below
            rep = {"level_ratio_max": None, "theta_max": None, "x_max": None,
                   **adv_lib.reach(res.K, res.u_max, e.lam, res.model_error)}
        else:  # lam = 0: the learner alone; the open loop is unstable
            rep = None
        reports.append(rep)
        ell_reports.append(ell)
    return dataclasses.replace(res, adversary=tuple(reports),
                               ellipsoid_adversary=tuple(ell_reports))


def _refuse(msg: str):
    """One line on stderr and exit status 2 (argparse's status, without its usage lines)."""
    import sys

    print(f"python -m corerl_jax.stability: error: {msg}", file=sys.stderr)
    raise SystemExit(2)


def _main_config(ap, args):
    """``--config``: the certificate of the config's env and prior; a refusal is one line
    on stderr and exit status 2."""
    from corerl_jax.stability import from_config

    if args.method not in (None, "robust"):
        _refuse(f"--config certifies with the robust method only, not --method {args.method}"
                " (drop --method)")
    if args.env != "cartpole" or args.prior != "hinf" or args.c_pi is not None:
        ap.error("--config: the env and prior come from the config (drop --env, --prior and"
                 " --c-pi)")
    if args.plants != "segment":
        ap.error("--plants: only without --config (the config's family is always true"
                 " simulator .. design model)")
    if args.cells is not None and args.cells < 1:
        ap.error(f"--cells must be >= 1, got {args.cells}")
    try:
        lams = _parse_lams(args.lams)
    except ValueError as e:
        ap.error(f"--lams: {e}")
    try:
        res = from_config.run_system(
            args.config, lams, adversary=not args.no_adversary, seed=args.seed,
            n_cells=args.cells or from_config.DEFAULT_CELLS)
    except ValueError as e:  # ConfigError and the certificate's refusals: one line each
        _refuse(str(e).splitlines()[0])
    if args.json:
        print(json.dumps(res, allow_nan=False))
    else:
        from_config.print_table(res)
    return res


def main(argv: Sequence[str] | None = None):
    """``python -m corerl_jax.stability``; bad arguments exit with status 2. Returns the
    ``StabilityResult`` (``--method paper``) or ``RobustResult`` (``--method robust``),
    with XLA's compile cache on, as for a sweep (compiling is most of a first run)."""
    from corerl_jax.runtime import compile_cache

    ap = _build_parser()
    args = ap.parse_args(argv)
    with compile_cache.scoped(not args.no_compile_cache):
        return _run(ap, args)


def _run(ap, args):
    if args.method is not None and args.method not in METHODS:
        ap.error(f"--method {args.method!r}: expected one of {list(METHODS)}")
    if args.config is not None:
        return _main_config(ap, args)
    args.method = args.method or "paper"
    if args.cells is not None:
        ap.error("--cells: only with --config")
    if args.plants not in ("segment", "true"):
        ap.error(f"--plants {args.plants!r}: expected 'segment' or 'true'")
    if args.env != "cartpole":
        ap.error(f"--env {args.env!r}: only 'cartpole' is supported")
    if args.prior != "hinf":
        ap.error(f"--prior {args.prior!r}: only 'hinf' is supported (the stability region "
                 "needs the H-infinity design's Riccati solution P and level gamma; the LQR "
                 "prior has neither)")
    try:
        lams = _parse_lams(args.lams)
    except ValueError as e:
        ap.error(f"--lams: {e}")
    c_pi = None
    if args.c_pi is not None:
        try:
            c_pi = float(args.c_pi)
        except ValueError:
            ap.error(f"--c-pi: {args.c_pi!r} is not a number")
        if not math.isfinite(c_pi) or c_pi < 0:
            ap.error(f"--c-pi must be finite and >= 0, got {args.c_pi!r}")
    for name, v in (("--samples", args.samples), ("--starts", args.starts)):
        if v < 1:
            ap.error(f"{name} must be >= 1, got {v}")
    if args.method == "robust":
        if c_pi is not None:
            ap.error("--c-pi: only for --method paper (the robust method bounds the learner by"
                     " the action bounds)")
        res = run_robust(lams, args.plants, adversary=not args.no_adversary)
        if args.json:
            print(json.dumps(res.to_json(), allow_nan=False))
        else:
            _print_robust(res)
        return res
    res = cartpole_stability(lams, c_pi, n_samples=args.samples, n_starts=args.starts,
                             seed=args.seed)
    if args.json:
        print(json.dumps(res.to_json(), allow_nan=False))
    else:
        _print_table(res)
    return res
