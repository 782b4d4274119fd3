"""Paper Fig. 4 (robust certificate and Theorem 2) and a Theorem 1 check on a cartpole DDPG
sweep; writes stability.md, stability.png (the robust sets with the late episodes' states),
stability_paper.png (Theorem 2 as the paper states it) and variance_scaling.png.

    python benchmarks/studies/reproduce_stability.py [--results DIR] [--report benchmarks/reports]

With ``--results`` it reads an existing cartpole sweep (``results.csv`` and
``probes.npz`` from ``python -m corerl_jax.sweep``); without, it runs the CPU default
(``configs/cartpole_ddpg_cpu.yaml``, about 3 minutes on 2 cores) into
``runs/reproduce_stability``. The report's statements are computed from the numbers.
"""

from __future__ import annotations

import sys
from pathlib import Path

if __name__ == "__main__":  # run as a file: import `benchmarks` from the repo root
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from corerl_jax.runtime.hostdevices import configure_host_devices

if __name__ == "__main__":
    configure_host_devices(sys.argv[1:])

# The host-device split above must precede the jax import below.
import argparse
import math
import os
import time

import numpy as np

from corerl_jax import config as config_lib
from corerl_jax import stability
from corerl_jax import sweep as sweep_lib
from corerl_jax.outputs import results, variance
from corerl_jax.variants import fixed_rows

EXTRA_LAMS = (10.0, 12.0)  # certified by the robust method but not in the paper's grid


def _f(x: float) -> str:
    return results.format_number(x)


def _g(x) -> str:
    return "–" if x is None else _f(x)


def robust_section(robust, replay: dict, seconds: float, load: str) -> list[str]:
    """The robust certificates' table and statements (all computed from the numbers)."""
    from corerl_jax.stability.figures import in_certified_set

    visited = {lam: d["obs"] for lam, d in replay.items()}
    prim = robust.primaries
    advs = robust.adversary or [None] * len(robust.lams)
    rows, ratios, data = [], [], []
    for c, e, a in zip(prim, robust.certificates, advs, strict=True):
        pts = visited.get(c.lam)
        vis_th = None if pts is None or not len(pts) else float(np.abs(pts[:, 2]).max())
        inside = None
        if c.certified and pts is not None and len(pts):
            inside = float(np.mean(in_certified_set(c, pts)))
        if c.certified and c.lam in replay:
            data.append((c.lam, stability.certificate_on_data(c, replay[c.lam], robust.u_max)))
        ratio = None
        if c.certified and a is not None and a["theta_reachable"] > 0:
            ratio = c.theta_bound / a["theta_reachable"]
            ratios.append((c.lam, ratio))
        kind = "–" if not c.certified else (f"{len(c.cells)} cells" if c is not e
                                             else "ellipsoid")
        rows.append(
            f"| {c.lam:g} | {'yes' if c.certified else '**no**'} | {kind} |"
            f" {_g(c.theta_bound)} | {_g(c.x_bound)} | {_g(a and a['level_ratio_max'])} |"
            f" {_g(a and a['theta_max'])} | {_g(a and a['theta_reachable'])} | {_g(ratio)} |"
            f" {_g(e.theta_bound)} | {_g(a and a['theta_reachable_switching'])} |"
            f" {_g(vis_th)} | {'–' if inside is None else f'{100 * inside:.0f}%'} |")
    cert = [c for c in prim if c.certified]
    n_starts = max([a.get("n_starts", 0) for a in advs if a] or [0])
    broken = [c.lam for c, a in zip(prim, advs, strict=True)
              if a is not None and a["level_ratio_max"] is not None
              and a["level_ratio_max"] > 1 + 1e-9]
    lower = [(c.lam, a["theta_reachable"]) for c, a in zip(prim, advs, strict=True)
             if a is not None and not c.certified]
    reasons = sorted({r for c, e, z in zip(prim, robust.certificates, robust.cells or prim,
                                           strict=True) if not c.certified
                      for r in ((z.reason if z is not e else ""), e.reason) if r})
    ell = [e for e in robust.certificates if e.certified]
    return [
        "## The robust certificates (`--method robust`)",
        "",
        "**Per-cell sets (the headline).** The plant family between the true cartpole and"
        " the prior's crude model is cut into cells; for each cell a convex set (a"
        " peak-to-peak invariant zonotope) such that for every plant of the cell, every"
        " learner action sequence within ±u_max and the saturating prior, a state of the set"
        " stays in it on the NONLINEAR cartpole. Whatever the unknown plant, its cell's set"
        " is invariant, so from the origin |θ| never exceeds the largest cell bound (the"
        " bound below). **One ellipsoid for all plants** (the column 'ellipsoid'): a"
        " stronger claim (one set, the plant may even switch every step), found only for"
        " large λ. docs/stability.md: derivations and assumptions.",
        "",
        "![stability](stability.png)",
        "",
        r"| λ | certified | set | \|θ\| bound (rad) | \|x\| bound (m) | adversary max gauge |"
        r" adversary max \|θ\| from the boundary | from the origin, one plant |"
        r" bound / one plant | ellipsoid \|θ\| bound | from the origin, plant switching |"
        r" max \|θ\| visited (late ep.) | visited states inside |",
        "|---:|:---:|:---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|",
        *rows,
        "",
        f"- Certified for λ ∈ {{{', '.join(f'{c.lam:g}' for c in cert)}}}; not certified"
        f" for λ ∈ {{{', '.join(f'{c.lam:g}' for c in prim if not c.certified)}}}"
        " (reasons: " + "; ".join(reasons) + ")."
        + (f" The common ellipsoid exists for λ ∈ {{{', '.join(f'{e.lam:g}' for e in ell)}}}."
           if ell else " No common ellipsoid exists at these λ."),
        f"- λ ∈ {{{', '.join(f'{v:g}' for v in EXTRA_LAMS)}}} are not in the sweep (no"
        " visited states); they show how the certified bound shrinks with λ.",
        f"- The adversary ({n_starts} starts on each attacked set's boundary; gradient"
        " ascent and greedy bang-bang on the set's support ratio, and a greedy search that"
        " switches among the cell's plants every step; the largest ratios re-checked with the"
        " exact gauge) "
        + (f"**broke a certificate at λ = {broken}**." if broken else
           "never drove a state out of a certified set (max gauge ≤ 1)."),
        "- Tightness: the certified |θ| bound is "
        + ", ".join(f"{r:.2f}× (λ = {lam:g})" for lam, r in ratios)
        + " the largest |θ| an adversarial learner reaches from the origin with ONE plant of"
        " the family (five plants tried, from the peak-to-peak optimal bang-bang sequence"
        " of each). That reach lies in its cell's set, so it bounds the best possible"
        " per-cell certificate from below. The plant-switching reach bounds only the common"
        " ellipsoid (a claim for switching plants); it exceeds the per-cell bounds, which do"
        " not claim switching across cells.",
        "- Without a certificate the reach still bounds any certified set that contains the"
        " origin from below: "
        + ("; ".join((f"λ = {lam:g}: the adversary topples the pole from the origin with a"
                      f" fixed plant (|θ| reaches {_f(one)} rad), so no bounded set certifies"
                      " it" if one > math.pi / 2 else f"λ = {lam:g}: |θ| ≥ {_f(one)}")
                     for lam, one in lower) or "none")
        + ".",
        "- On learning's own transitions (the late episodes in the replay buffers: the"
        " actor's action plus exploration noise; the true plant's cell): "
        + ("; ".join(f"λ = {lam:g}: {d['inside']} of {d['n']} start inside the set,"
                     f" {d['left']} of those leave it"
                     + (f" ({d['left_with_u_rl_out_of_bounds']} with |u_rl| > u_max)"
                        if d["left"] else "") for lam, d in data) or "no replay data")
        + ".",
        "- The issue's targets: docs/stability.md, 'The targets of issue 16'.",
        f"- The certificates took {seconds:.1f} s (per-cell sets"
        f" {robust.cells_seconds:.1f} s, LMIs {robust.seconds:.1f} s; load average {load})"
        f" for the {len(robust.lams)} λ above.",
        "",
    ]


def report(cols: dict, res, summary: list[dict], table: dict, command: str,
           robust_lines: list[str] | None = None) -> str:
    js = res.to_json()
    inside = [r for r in summary if r["inside"]]
    inside_lams = ", ".join(f"λ={r['lam']:g}" for r in inside)
    left_c = [r for r in summary if r["inside_box"] is False]
    left_lams = ", ".join(f"λ={r['lam']:g}" for r in left_c)
    th = [r["max_abs_theta"] for r in summary]
    min_bound = min(r["theta_bound"] for r in summary)
    lines = [
        "# Stability during learning (paper Fig. 4) and the Theorem 1 variance scaling",
        "",
        f"Produced by `{command}` (regenerated by it). The robust table alone:"
        " `python -m corerl_jax.stability --env cartpole --method robust --lams 0,1,2,4,8,16`;"
        " the paper's: `python -m corerl_jax.stability --env cartpole --method paper`.",
        "",
        *(robust_lines or []),
        "## Theorem 2 as the paper states it (`--method paper`): vacuous here",
        "",
        f"Constants (docs/stability.md): C_D = {_f(js['C_D'])} (sampling {_f(js['C_D_sampled'])},"
        f" gradient ascent {_f(js['C_D_ascent'])}), C_π = {_f(js['C_pi'])} N,"
        f" σ_m = {_f(js['sigma_m'])}, ‖P‖ = {_f(js['P_norm'])}, ‖PB2‖ = {_f(js['PB2_norm'])},"
        f" γ = {_f(js['gamma'])}.",
        "",
        "![stability, paper](stability_paper.png)",
        "",
        r"| λ | max \|θ\| in training (rad) | θ bound (discrete) | max \|x\| (m) | x bound"
        " (discrete) | inside | runs (diverged) |",
        "|---:|---:|---:|---:|---:|:---:|---:|",
        *[f"| {r['lam']:g} | {_f(r['max_abs_theta'])} | {_f(r['theta_bound'])} |"
          f" {_f(r['max_abs_x'])} | {_f(r['x_bound'])} | {'yes' if r['inside'] else 'no'} |"
          f" {r['n_runs']} ({r['n_diverged']}) |" for r in summary],
        "",
        f"- The measured maxima stay inside the discrete-time bound for {len(inside)} of"
        f" {len(summary)} λ values"
        + (f" ({inside_lams})." if inside else ".")
        + " The bound shrinks with λ from"
        f" {_f(summary[0]['theta_bound'])} to {_f(summary[-1]['theta_bound'])} rad in θ; the"
        f" measured maximum |θ| goes from {_f(th[0])} to {_f(th[-1])} rad.",
        (f"- **The guarantee is vacuous for this design**: the θ bound exceeds the set C's own"
         f" |θ| ≤ {_f(res.box[2])} rad for every λ (smallest bound {_f(min_bound)}"
         " rad), so 'inside' above says nothing; docs/stability.md explains why (‖P‖ and its"
         " conditioning, prior saturation outside the analysis)."
         if res.box is not None and min_bound > res.box[2]
         else "- The bound is tighter than the set C's box for some λ."),
        f"- Runs leave the state box of the set C (where the analysis holds) for"
        f" {left_lams or 'no λ'}.",
        "- The theoretical set is conservative by construction (worst-case C_D over the box"
        " of C and C_π from the action bounds); a measured maximum outside it means the run"
        " left the region where the analysis holds (e.g. the pole fell), not a"
        " contradiction of the theorem, whose premise is a state in C.",
        "",
        "## Theorem 1: variance of the mixed policy across seeds",
        "",
        "The deterministic mixed action at 16 fixed probe states, after the listed"
        " episodes; variance across seeds, averaged over the probe states, relative to"
        " λ = 0 (`corerl_jax/outputs/variance.py`).",
        "",
        "![variance scaling](variance_scaling.png)",
        "",
        "| λ | predicted (1+λ)^-2 | "
        + " | ".join(f"after ep. {e + 1}" for e in table["episodes"]) + " |",
        "|---:|---:|" + "---:|" * len(table["episodes"]),
        *[f"| {lam:g} | {_f(p)} | " + " | ".join(_f(v) for v in r) + " |"
          for lam, p, r in zip(table["lams"], table["predicted"], table["ratio"], strict=True)],
        "",
    ]
    ratio = np.asarray(table["ratio"])
    pred = np.asarray(table["predicted"])[:, None]
    below = int(np.sum(ratio[1:] <= pred[1:] * 1.5))
    lines.append(
        f"- {below} of {ratio[1:].size} measured ratios (λ > 0, all training points) are at"
        " or below 1.5× the prediction (1/(1+λ))²: the spread across seeds falls about as"
        " fast as predicted or faster, not at every point. Where it falls faster, the RL"
        " policies themselves agree more across seeds under regularisation (Theorem 1"
        " assumes the RL policy's own variance is the same for every λ); where it is above,"
        " the RL policies of that λ spread more."
    )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--results", type=Path, default=None, help="an existing cartpole sweep dir")
    p.add_argument("--config", default="configs/cartpole_ddpg_cpu.yaml")
    p.add_argument("--out", type=Path, default=Path("runs/reproduce_stability"))
    p.add_argument("--report", type=Path, default=Path("benchmarks/reports"))
    p.add_argument("--host-devices", type=int, default=None)
    args = p.parse_args(argv)

    run_dir = args.results
    if run_dir is None:
        cfg = config_lib.load(args.config)
        out = sweep_lib.run(cfg)
        sweep_lib.write_outputs(out, args.out, argv)
        run_dir = args.out
    cols = results.read_csv(run_dir / "results.csv")
    if set(cols["env"]) != {"cartpole"}:
        print(f"error: {run_dir} is not a cartpole sweep", file=sys.stderr)
        return 2
    lams = sorted({float(x) for x in cols["lam"][fixed_rows(cols)]})
    res = stability.cartpole_stability(lams)
    args.report.mkdir(parents=True, exist_ok=True)
    stability.plot_stability(cols, res, args.report / "stability_paper.png")
    # The sweep's lambdas plus two between 8 and 16, to show how the certified set shrinks.
    robust_lams = sorted(set(lams) | set(EXTRA_LAMS))
    t0 = time.perf_counter()
    robust = stability.cartpole_robust(robust_lams)
    seconds = time.perf_counter() - t0
    load = "n/a"
    if os.path.exists("/proc/loadavg"):
        with open("/proc/loadavg") as f:
            load = " ".join(f.read().split()[:3])
    from corerl_jax.stability.cli import run_robust

    robust = run_robust(robust_lams)
    replay = stability.replay_rows(run_dir, fields=("obs", "next_obs", "u_rl"))
    stability.plot_certified_sets(robust, args.report / "stability.png",
                                  {lam: d["obs"] for lam, d in replay.items()},
                                  adversary=robust.adversary)
    robust_lines = robust_section(robust, replay, seconds, load)
    table = variance.scaling_table(variance.load_probes(run_dir))
    variance.plot_variance_scaling(table, args.report / "variance_scaling.png")
    summary = stability.stability_summary(cols, res)
    command = "python benchmarks/studies/reproduce_stability.py " + " ".join(argv or sys.argv[1:])
    text = report(cols, res, summary, table, command.strip(), robust_lines)
    (args.report / "stability.md").write_text(text)
    print(f"wrote {args.report / 'stability.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
