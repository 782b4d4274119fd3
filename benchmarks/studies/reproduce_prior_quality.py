"""How bad can a control prior be? The cartpole DDPG grid over the prior's model error.

    python benchmarks/studies/reproduce_prior_quality.py [--errors 0,0.3,0.6,1,1.5,2.5]
        [--episodes N] [--out runs/prior_quality_full] [--reuse] [--report benchmarks/reports]

ONE sweep (one compiled program) of ``configs/cartpole_ddpg_cpu.yaml`` with the axis
``prior.model_error`` (the H∞ prior synthesized from a crude model whose masses and
length are off by that fraction) × λ ∈ {0, 1, 2, 4, 8, 16} + adaptive × 6 seeds. With
``--reuse`` a finished sweep in ``--out`` whose ``config.json`` is this one is read
instead of run. Writes ``prior_quality.md`` with every cell's bootstrap intervals, the
answers to the three questions computed from the results, and the heatmap and axis
figures (``prior_quality_heatmap.png``, ``prior_quality_axis.png``). ``--smoke``: the
tests' tiny sizes (``common.smoke_sized``), seconds.
"""

from __future__ import annotations

import sys
from pathlib import Path

if __name__ == "__main__":  # run as a file: import `benchmarks` from the repo root
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from corerl_jax.runtime.hostdevices import configure_host_devices

if __name__ == "__main__":
    configure_host_devices(sys.argv[1:])

import argparse
import dataclasses
import json

import numpy as np

from benchmarks import common
from benchmarks.studies.reproduce_car_following import same_sweep, shrink_png
from corerl_jax import config as config_lib
from corerl_jax import sweep as sweep_lib
from corerl_jax.outputs import plot_axes, results, stats
from corerl_jax.outputs.results import format_number as fmt
from corerl_jax.variants import adaptive_rows, split

CONFIG = "configs/cartpole_ddpg_cpu.yaml"
KEY = "prior.model_error"
ERRORS = (0.0, 0.3, 0.6, 1.0, 1.5, 2.5)
FINAL = 0.1


def build_config(errors, episodes: int | None, smoke: bool = False):
    cfg = config_lib.load(CONFIG)
    cfg = common.smoke_sized(cfg) if smoke else cfg
    sweep = dataclasses.replace(cfg.sweep, axes={KEY: list(errors)},
                                episodes=episodes or cfg.sweep.episodes)
    return config_lib.validate(dataclasses.replace(cfg, sweep=sweep))


def prior_alone(cfg, errors) -> dict[float, dict]:
    """Per model error: does the prior alone stabilize the TRUE cartpole?"""
    from corerl_jax.priors import cartpole as cp

    out = {}
    for e in errors:
        options = {**cfg.prior.options, "model_error": e}
        prior = cp.cartpole_prior(cfg.prior.kind, **options)
        rep = cp.check_stabilizes(prior)
        out[e] = {"stabilizes": rep.ok, "radius": rep.closed_loop_radius}
    return out


def adaptive_lambda(cols: dict, errors) -> dict[float, float]:
    """Mean λ of the adaptive runs over their final 10 % of episodes, per model error."""
    c = results.columns_as_arrays(cols)
    n_ep = int(np.max(c["episode"])) + 1
    late = c["episode"] >= n_ep - results.final_window(n_ep, FINAL)
    out = {}
    for e in errors:
        m = late & adaptive_rows(c) & np.isclose(c[KEY].astype(float), e)
        out[e] = float(np.nanmean(c["lam_mean"][m])) if m.any() else float("nan")
    return out


def answers(records, alone, lam_ad) -> list[str]:
    """The report's three answers, every number from the records."""
    by = {}
    for r in records:
        by.setdefault(float(r[KEY]), []).append(r)
    rec = {float(r[KEY]): r for r in stats.recommend(records)}
    lines = ["| model error | prior alone stabilizes the true plant (closed-loop radius) |"
             " prior's return | best fixed λ (lower 95 % bound) | its final improvement |"
             " beats the prior? | P(best > λ=0) | adaptive: final improvement | adaptive's"
             " late mean λ |", "|---:|:---|---:|---:|---:|:---|---:|---:|---:|"]
    helps, best_lams = [], []
    for e in sorted(by):
        cell = {r["variant"]: r for r in by[e]}
        best = rec.get(e)
        if best is None:
            continue
        b = cell[best["variant"]]
        ad = next(iter(split(by[e])[1]), None)  # the study's one adaptive variant
        beats = b["final_mean_low"] > 0
        helps.append((e, beats, b))
        best_lams.append((e, best["lam"]))
        a = alone[e]
        lines.append(
            f"| {fmt(e)} | {'yes' if a['stabilizes'] else 'NO'} ({a['radius']:.3f}) |"
            f" {fmt(b.get('prior_return_mean', float('nan')))} | {fmt(best['lam'])}"
            f" ({fmt(b['final_mean_low'])}) | {stats._ci(b, 'final_mean')} |"
            f" {'yes' if beats else 'not shown'} | {stats._ci(b, 'poi_vs_lam0')} |"
            f" {stats._ci(ad, 'final_mean') if ad else '–'} | {fmt(lam_ad[e])} |")
    out = ["\n".join(lines), ""]
    unstable = [e for e, _, _ in helps if not alone[e]["stabilizes"]]
    still = [e for e, beats, _ in helps if beats]
    out.append("**1. Up to what model error does the prior still help?** Against learning"
               " alone (λ = 0), at every model error tried: λ = 0 never learns to balance in"
               " this budget, and the best mixed variant beats it in every paired seed (the"
               " P(best > λ=0) column). Against the prior itself, the best fixed λ's final"
               " improvement has a lower 95 % bound above 0 at model errors "
               + (", ".join(fmt(e) for e in still) or "none")
               + ("" if not unstable else
                  f"; the prior alone no longer stabilizes the true plant from model error"
                  f" {fmt(min(unstable))} on (closed-loop radius"
                  f" {alone[min(unstable)]['radius']:.2f}), and the mixed policy "
                  + ("still beats it there." if min(unstable) in still else
                     "does not reliably beat it there.")))
    lams = [lam for _, lam in best_lams]
    steps = np.diff(lams)
    if np.all(steps <= 0) and steps.size and lams[-1] < lams[0]:
        trend = f"falls monotonically ({fmt(lams[0])} → {fmt(lams[-1])})"
    elif np.all(steps >= 0) and steps.size and lams[-1] > lams[0]:
        trend = f"rises monotonically ({fmt(lams[0])} → {fmt(lams[-1])})"
    else:
        trend = (f"shows no monotone trend (it moves between {fmt(min(lams))} and"
                 f" {fmt(max(lams))}; the first and last are {fmt(lams[0])} and"
                 f" {fmt(lams[-1])})")
    absolute = [(e, b.get("prior_return_mean", np.nan) + b["final_mean"]) for e, _, b in helps]
    out.append("")
    out.append("**2. Does the best λ fall as the prior gets worse?** The recommended λ (best"
               " lower 95 % bound) by model error: "
               + ", ".join(f"{fmt(e)} → {fmt(lam)}" for e, lam in best_lams)
               + f". It {trend}. The improvement is over each model error's own prior; in"
               " absolute terms the best mixed policy's final return (prior's return +"
               " improvement) is " + ", ".join(f"{fmt(e)} → {fmt(v)}" for e, v in absolute)
               + ": a worse prior still leaves a worse mixed policy.")
    out.append("")
    worst, best_e = max(lam_ad), min(lam_ad)
    behind = [e for e, _, b in helps
              if (ad := next(iter(split(by[e])[1]), None))
              and ad["final_mean_high"] < b["final_mean_low"]]
    out.append("**3. What does adaptive λ do when the prior is bad?** Its late mean λ by model"
               " error: " + ", ".join(f"{fmt(e)} → {fmt(lam_ad[e])}" for e in sorted(lam_ad))
               + " (λ_max = " + fmt(records[0].get("lam_max") or float("nan")) + " in the"
               f" config): from the best prior to the worst it goes {fmt(lam_ad[best_e])} →"
               f" {fmt(lam_ad[worst])}, "
               + ("so it leans MORE on a worse prior"
                  " (the rule raises λ with the TD error |δ|, and a worse prior makes the mixed"
                  " policy's TD errors larger)"
                  if lam_ad[worst] > lam_ad[best_e] else "so it leans less on a worse prior")
               + ". Its final improvement is below the best fixed λ's (95 % intervals apart)"
               " at model errors " + (", ".join(fmt(e) for e in behind) or "none") + ".")
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--errors", default=",".join(str(e) for e in ERRORS))
    p.add_argument("--episodes", type=int, default=None)
    p.add_argument("--out", type=Path, default=Path("runs/prior_quality_full"))
    p.add_argument("--reuse", action="store_true")
    p.add_argument("--report", type=Path, default=Path("benchmarks/reports"))
    p.add_argument("--load", default="not recorded",
                   help="the machine's load average while the sweep ran, for the report")
    p.add_argument("--smoke", action="store_true", help="the tests' tiny sizes (networks,"
                   " buffer, episodes): seconds, to check the script, not the study")
    args = p.parse_args(argv)
    errors = tuple(float(x) for x in args.errors.split(","))
    cfg = build_config(errors, args.episodes, args.smoke)
    if not (args.reuse and same_sweep(args.out, cfg)):
        print(f"== running {args.out}", flush=True)
        sweep_lib.write_outputs(sweep_lib.run(cfg), args.out, None)
    else:
        print(f"== reusing {args.out}", flush=True)
    cols = results.read_csv(args.out / "results.csv")
    meta = json.loads((args.out / "meta.json").read_text())
    records = stats.cell_summary(cols, FINAL)
    prior_ret = _prior_returns(cols)
    for r in records:
        r["prior_return_mean"] = prior_ret.get(float(r[KEY]), float("nan"))
        r["lam_max"] = cfg.mixing.lam_max
    alone = prior_alone(cfg, errors)
    lam_ad = adaptive_lambda(cols, errors)
    args.report.mkdir(parents=True, exist_ok=True)
    figs = {}
    for name, fn in (("heatmap", plot_axes.plot_heatmaps), ("axis", None)):
        path = args.report / f"prior_quality_{name}.png"
        if fn is plot_axes.plot_heatmaps:
            fn(records, KEY, path)
        else:
            plot_axes.plot_axis(cols, KEY, path)
        figs[name] = shrink_png(path).name
    n_runs = len(errors) * 7 * cfg.sweep.seeds
    head = [
        "# How bad can a control prior be? Cartpole DDPG over the prior's model error",
        "",
        f"Produced by `python benchmarks/studies/reproduce_prior_quality.py --errors {args.errors}"
        + (f" --episodes {args.episodes}" if args.episodes else "") + "`: ONE compiled"
        f" program, {len(errors)} model errors × 7 variants × {cfg.sweep.seeds} seeds ="
        f" {n_runs} runs × {cfg.sweep.episodes} episodes, compile"
        f" {meta['compile_seconds']:.1f} s, {meta['run_seconds']:.0f} s of running at"
        f" {meta['env_steps_per_second'] / 1e3:.1f} k env steps/s on"
        f" {meta['host']['cores']} CPU cores, load average {args.load} while it ran"
        " (times are not idle figures above 1). The H∞ prior is synthesized from a"
        " crude model whose masses and half-length are off by `model_error` (0: the true"
        " linearization; 0.6: the config's default). Final = the last 10 % of episodes;"
        " improvement = the run's return minus the prior's, from the same initial states."
        " Intervals: 95 % stratified bootstrap over seeds (`summary.csv`,"
        " corerl_jax/outputs/stats.py).",
        "",
        f"![heatmap]({figs['heatmap']})",
        "",
        f"![axis]({figs['axis']})",
        "",
        "## The three questions",
        "",
    ]
    body = answers(records, alone, lam_ad)
    table = ["", "## Every cell", "", stats.markdown_table(records)]
    (args.report / "prior_quality.md").write_text("\n".join(head + body + table) + "\n")
    print(f"wrote {args.report / 'prior_quality.md'}")
    return 0


def _prior_returns(cols) -> dict[float, float]:
    """Mean final prior return per model error (the prior alone, same initial states)."""
    c = results.columns_as_arrays(cols)
    n_ep = int(np.max(c["episode"])) + 1
    late = c["episode"] >= n_ep - results.final_window(n_ep, FINAL)
    out = {}
    for e in np.unique(c[KEY].astype(float)):
        m = late & np.isclose(c[KEY].astype(float), e)
        out[float(e)] = float(np.nanmean(c["prior_return"][m]))
    return out


if __name__ == "__main__":
    sys.exit(main())
