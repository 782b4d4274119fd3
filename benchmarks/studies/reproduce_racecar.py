"""Reproduce the paper's TORCS DDPG study (sec. 6.3, Fig. 3 bottom) on the JAX racecar.

    python benchmarks/studies/reproduce_racecar.py [--config configs/racecar_ddpg_cpu.yaml]
        [--seeds N] [--episodes N] [--out runs/reproduce_racecar]
        [--results DIR] [--report benchmarks/reports]

Runs the sweep of ``--config`` (λ grid plus adaptive; ``--seeds``/``--episodes`` override
the config's), writes the full results to ``--out``, then ``racecar.md`` and its figures
(``racecar_*.png``) to ``--report``. ``--results DIR`` skips the sweep and reports on the
output of ``python -m corerl_jax.sweep CONFIG --out DIR`` (``results.csv``, ``meta.json``
and the figures there). The paper's metric is the lap time, as improvement over the
prior (``prior_lap_time - lap_time``, > 0: faster than the prior); an episode without a
completed lap has no lap time, so the fraction of episodes with a lap is reported beside
it. Every statement in the report's answers is computed from the results. Text below
the ``DISCUSSION_MARKER`` line of an existing report (the hand-written comparison with
the paper) is kept when the report is regenerated. ``--smoke``: the tests' tiny sizes
(``common.smoke_sized``), seconds.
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
import dataclasses
import itertools
import json
import math
import shutil

import numpy as np

from benchmarks import common
from benchmarks.studies.reproduce_cartpole_ddpg import write_report
from corerl_jax import config as config_lib
from corerl_jax.outputs import results, stats
from corerl_jax.variants import Variant, split

FINAL_FRACTION = 0.2  # the final window: the last 20% of each run's episodes
PREFIX = "racecar_"
LAP_PNG = "lap_time.png"
DPI = 90


def _fmt(x: float) -> str:
    return results.format_number(x)


def _pct(x: float) -> str:
    return "–" if math.isnan(x) else f"{100 * x:.0f}%"


def _nanmean(x) -> float:
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    return float(np.mean(x)) if x.size else math.nan


def _nanstd(x) -> float:
    x = np.asarray(x, float)
    x = x[np.isfinite(x)]
    return float(np.std(x)) if x.size else math.nan


def _label(info: dict) -> str:
    return f"λ={info['lam']:g}" if Variant.from_record(info).is_fixed else str(info["variant"])


def lap_summary(cols: dict, final_fraction: float = FINAL_FRACTION) -> list[dict]:
    """Lap-time statistics per variant (order of :func:`results.variant_order`).

    Diverged runs are excluded. Per row, ``lap_gain = prior_lap_time - lap_time`` (NaN
    where either lap is missing). Keys per variant: ``label, lam_mode, lam, n_seeds``;
    ``completed_all`` / ``completed_final``: fraction of episodes with a lap (all
    episodes; the final windows); ``prior_completed_all``; ``final_lap_gain``: mean over
    seeds of each seed's mean ``lap_gain`` over its final-window laps (seeds without a
    lap there are left out), ``final_lap_gain_std``: the std of those per-seed means,
    ``final_seeds_with_lap``; ``all_lap_gain_mean`` / ``all_lap_gain_std``: mean and std of
    ``lap_gain`` over all completed laps of all seeds; ``final_lap_time``: mean of the
    final-window lap times; ``best_lap_time`` and ``best_lap_gain``: the fastest lap of
    the variant and its gain; ``first_lap_episode``: the earliest episode with a lap
    (over seeds; NaN if none); ``prior_lap_time``: mean prior lap over the variant's rows;
    ``final_progress_gain``: mean over seeds of the final-window mean of
    ``progress_m - prior_progress_m`` (metres, defined with or without a lap).
    """
    c = results.exclude_diverged(results.columns_as_arrays(cols))
    gain_all = c["prior_lap_time"] - c["lap_time"]
    out = []
    for info in results.variant_order(c):
        in_v = c["variant"] == info["variant"]
        seeds = np.unique(c["seed"][in_v])
        per_seed_gain, final_done, final_laps, final_prog = [], [], [], []
        for seed in seeds:
            idx = np.flatnonzero(in_v & (c["seed"] == seed))
            idx = idx[np.argsort(c["episode"][idx], kind="stable")]
            last = idx[len(idx) - results.final_window(len(idx), final_fraction):]
            done = np.isfinite(c["lap_time"][last])
            final_done.append(done)
            final_laps.append(c["lap_time"][last][done])
            final_prog.append(float(np.mean(c["progress_m"][last] - c["prior_progress_m"][last])))
            if np.any(done):
                per_seed_gain.append(_nanmean(gain_all[last]))
        lap = c["lap_time"][in_v]
        done_v = np.isfinite(lap)
        finals = np.concatenate(final_laps) if final_laps else np.zeros(0)
        best = int(np.argmin(np.where(done_v, lap, np.inf))) if np.any(done_v) else -1
        out.append({
            "label": _label(info), "variant": info["variant"], "lam_mode": info["lam_mode"],
            "lam": info["lam"], "n_seeds": len(seeds),
            "completed_all": float(np.mean(done_v)),
            "completed_final": float(np.mean(np.concatenate(final_done))),
            "prior_completed_all": float(np.mean(np.isfinite(c["prior_lap_time"][in_v]))),
            "final_lap_gain": _nanmean(per_seed_gain),
            "final_lap_gain_std": _nanstd(per_seed_gain),
            "final_seeds_with_lap": len(per_seed_gain),
            "all_lap_gain_mean": _nanmean(gain_all[in_v]),
            "all_lap_gain_std": _nanstd(gain_all[in_v]),
            "final_lap_time": _nanmean(finals),
            "best_lap_time": float(lap[best]) if best >= 0 else math.nan,
            "best_lap_gain": float(gain_all[in_v][best]) if best >= 0 else math.nan,
            "first_lap_episode": (float(np.min(c["episode"][in_v][done_v])) if np.any(done_v)
                               else math.nan),
            "prior_lap_time": _nanmean(c["prior_lap_time"][in_v]),
            "final_progress_gain": float(np.mean(final_prog)),
        })
    return out


def lap_markdown(laps: list[dict]) -> str:
    head = ["variant", "seeds", "episodes with a lap (all / final)",
            "final lap gain (s, mean ± std over seeds)", "lap gain over all laps (mean ± std)",
            "final lap time (s)", "best lap (s)", "first lap at episode",
            "final progress − prior's (m)"]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join([":---"] + ["---:"] * 8) + "|"]
    for r in laps:
        lines.append("| " + " | ".join([
            r["label"], str(r["n_seeds"]),
            f"{_pct(r['completed_all'])} / {_pct(r['completed_final'])}",
            f"{_fmt(r['final_lap_gain'])} ± {_fmt(r['final_lap_gain_std'])}"
            + (f" ({r['final_seeds_with_lap']} seeds)" if r["final_seeds_with_lap"]
               < r["n_seeds"] else ""),
            f"{_fmt(r['all_lap_gain_mean'])} ± {_fmt(r['all_lap_gain_std'])}",
            _fmt(r["final_lap_time"]), _fmt(r["best_lap_time"]),
            "–" if math.isnan(r["first_lap_episode"]) else f"{r['first_lap_episode']:.0f}",
            _fmt(r["final_progress_gain"]),
        ]) + " |")
    return "\n".join(lines) + "\n"


def answers(laps: list[dict], summary: list[dict], cols: dict,
            warmup_episodes: int = 0) -> list[str]:
    """The report's questions, answered from the lap and reward summaries.

    ``warmup_episodes``: the adaptive variant's warm-up (its mean λ after it is reported).
    """
    lines = []
    c = results.exclude_diverged(results.columns_as_arrays(cols))
    prior = c["prior_lap_time"]
    done_p = np.isfinite(prior)
    lines.append(
        f"**The prior's lap.** The PID prior completes a lap in {_pct(float(np.mean(done_p)))}"
        f" of the {prior.size} episodes (the same start states as the learners), in"
        f" {_fmt(_nanmean(prior))} s on average (range {_fmt(float(np.min(prior[done_p])))}"
        f"–{_fmt(float(np.max(prior[done_p])))} s)." if np.any(done_p) else
        "**The prior's lap.** The prior completes no lap in these episodes: no lap time"
        " is measurable (episodes too short for the track)."
    )
    with_lap = [r for r in laps if r["completed_final"] > 0]
    lines.append(
        "**Which variants complete a lap?** Fraction of final-window episodes with a lap: "
        + ", ".join(f"{_pct(r['completed_final'])} ({r['label']})" for r in laps)
        + "; over all episodes: "
        + ", ".join(f"{_pct(r['completed_all'])} ({r['label']})" for r in laps) + "."
    )
    if with_lap:
        best = max(with_lap, key=lambda r: r["final_lap_gain"])
        faster = [r["label"] for r in with_lap if r["final_lap_gain"] > 0]
        lines.append(
            "**Lap-time improvement over the prior** (prior − variant, s, final window, over"
            " the laps completed): "
            + ", ".join(f"{_fmt(r['final_lap_gain'])} ± {_fmt(r['final_lap_gain_std'])}"
                        f" ({r['label']})" for r in with_lap)
            + f". Largest: {best['label']}"
            + (f"; faster than the prior: {', '.join(faster)}." if faster
               else "; no variant's final laps are faster than the prior's on average.")
        )
        for a in split(with_lap)[1]:
            rank = 1 + sum(r["final_lap_gain"] > a["final_lap_gain"] for r in with_lap)
            in_a = (c["variant"] == a["variant"]) & (c["episode"] >= warmup_episodes)
            lines.append(
                f"**Is adaptive λ best (the paper's finding)?** Adaptive ranks {rank} of"
                f" {len(with_lap)} variants with laps by final lap gain"
                f" ({_fmt(a['final_lap_gain'])} s, laps in {_pct(a['completed_final'])} of"
                f" its final episodes); its fastest lap {_fmt(a['best_lap_time'])} s"
                f" (gain {_fmt(a['best_lap_gain'])} s)."
                + (" Yes." if rank == 1 else " No.")
                + f" Its mean λ after the {warmup_episodes}-episode warm-up:"
                f" {_fmt(_nanmean(c['lam_mean'][in_a]))} (λ_max"
                f" {_fmt(_nanmean(c['lam_max'][in_a]))})."
            )
        fastest = min(with_lap, key=lambda r: r["best_lap_time"])
        lines.append(
            f"**Fastest lap of any run:** {_fmt(fastest['best_lap_time'])} s ({fastest['label']},"
            f" {_fmt(fastest['best_lap_gain'])} s faster than the prior from the same start)."
        )
    else:
        lines.append("**Lap-time improvement over the prior:** no variant completes a lap in"
                     " its final episodes, so none is measurable.")
    fixed = split(summary)[0]
    stds = [r["all_episode_std"] for r in fixed]
    n_drops = sum(b <= a for a, b in itertools.pairwise(stds))
    lines.append(
        "**Does the variance fall as λ grows?** Std of the reward improvement over all"
        " episodes of all seeds: "
        + ", ".join(f"{_fmt(r['all_episode_std'])} ({_label(r)})" for r in summary)
        + f" ({n_drops} of {len(stds) - 1} steps between fixed λ fall); std across seeds of"
        " the final reward improvement: "
        + ", ".join(f"{_fmt(r['final_std_across_seeds'])} ({_label(r)})" for r in summary)
        + "."
    )
    beats = [_label(r) for r in summary if r["final_mean_improvement"] > 0]
    best_r = max(summary, key=lambda r: r["final_mean_improvement"])
    lines.append(
        "**Reward improvement over the prior** (final window, mean ± std over seeds): "
        + ", ".join(f"{_fmt(r['final_mean_improvement'])} ± {_fmt(r['final_std_across_seeds'])}"
                    f" ({_label(r)})" for r in summary)
        + f". Best: {_label(best_r)}; above the prior: "
        + (", ".join(beats) if beats else "none") + "."
    )
    return lines


def plot_laps(cols: dict, path: Path) -> Path:
    """Two small panels: fraction of episodes with a lap, and the lap gain, per episode."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    from corerl_jax.outputs.plot import moving_average

    c = results.exclude_diverged(results.columns_as_arrays(cols))
    gain = c["prior_lap_time"] - c["lap_time"]
    fig = Figure(figsize=(9.0, 3.2))
    FigureCanvasAgg(fig)
    ax_done, ax_gain = fig.subplots(1, 2)
    colors = ["#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#e377c2", "#7f7f7f"]
    for i, info in enumerate(results.variant_order(c)):
        in_v = c["variant"] == info["variant"]
        eps = np.unique(c["episode"][in_v])
        done = np.array([np.mean(np.isfinite(c["lap_time"][in_v & (c["episode"] == e)]))
                         for e in eps])
        g = np.array([_nanmean(gain[in_v & (c["episode"] == e)]) for e in eps])
        style = ({"color": "#d62728", "linestyle": "--"} if Variant.from_record(info).is_adaptive
                 else {"color": colors[i % len(colors)]})
        window = max(1, min(5, len(eps) // 10))
        ax_done.plot(eps, moving_average(done, window), label=_label(info), **style)
        ax_gain.plot(eps, g, marker=".", markersize=3, linewidth=0.8, **style)
    ax_done.set(xlabel="episode", ylabel="episodes with a lap (mean over seeds)",
                ylim=(-0.03, 1.03), title="lap completed")
    ax_gain.axhline(0.0, color="black", linestyle=":", linewidth=1)
    ax_gain.set(xlabel="episode", ylabel="prior lap − lap (s)",
                title="lap-time improvement (completed laps)")
    ax_done.legend(fontsize=7)
    for ax in (ax_done, ax_gain):
        ax.tick_params(labelsize=7)
        ax.xaxis.label.set_size(8)
        ax.yaxis.label.set_size(8)
        ax.title.set_size(9)
    fig.tight_layout()
    fig.savefig(path, dpi=DPI)
    return path


def report(cfg, meta: dict, cols: dict, command: str, figures: list[str]) -> str:
    summary = stats.summarize(cols, final_fraction=FINAL_FRACTION)
    laps = lap_summary(cols)
    d, s, e, m = cfg.ddpg, cfg.sweep, cfg.env.params, cfg.mixing
    n_runs = len({(v, sd) for v, sd in zip(cols["variant"], cols["seed"], strict=True)})
    steps = round(float(e.get("max_seconds", 150.0)) / 0.02)
    env_steps, run_s = meta["env_steps"], meta["run_seconds"]
    lines = [
        "# CORE-RL DDPG on the JAX racecar: the paper's TORCS study (CPU default)",
        "",
        f"Produced by `{command}` (this file is regenerated by it).",
        "",
        f"- Config `{meta.get('config_path', '?')}`: track `{e.get('track', 'speedway')}`,"
        f" episodes of {float(e.get('max_seconds', 150.0)):g} s ({steps} steps),"
        f" {s.seeds} seeds × λ ∈ {{{', '.join(f'{x:g}' for x in s.lams)}}}"
        + (f" + adaptive (λ_max {m.lam_max:g}, C {m.lam_c:g}, λ = {m.lam_warmup:g} for the"
           f" first {m.warmup_episodes} episodes)" if s.adaptive else "")
        + f", {s.episodes} episodes per run, networks {d.hidden[0]}-{d.hidden[1]},"
        f" lr {d.actor_lr:g}/{d.critic_lr:g}, γ {d.gamma:g}, τ {d.tau:g}, batch {d.batch_size},"
        f" OU σ {d.noise_sigma:g} θ {d.noise_theta:g}, prior `{cfg.prior.kind}` (the"
        " reference PID gains).",
        f"- Machine: {meta['device']['used']} × {meta['device']['platform']} device(s),"
        f" {meta['host']['cores']} cores; jax {meta['versions']['jax']}; commit"
        f" {str(meta.get('git_commit', '?'))[:8]}.",
        f"- Time: compile {meta['compile_seconds']:.1f} s, run {run_s:.1f} s"
        f" ({run_s / max(s.episodes, 1):.1f} s per episode of all {n_runs} runs);"
        f" {meta['env_steps_per_second']:,.0f} learner env steps/s for all runs together"
        f" ({env_steps:,} steps; each also takes a gradient step, and each episode adds a"
        " prior rollout of the same length and, every"
        f" {s.eval_every} episodes, an evaluation rollout, not counted).",
        "",
        *[f"![{name}]({name})\n" for name in figures],
        "## Lap times",
        "",
        f"Lap gain = prior's lap time − the variant's, from the same start (> 0: faster)."
        f" Final = the last {FINAL_FRACTION:.0%} of each run's episodes; ± is the std across"
        " seeds of each seed's final mean (seeds without a final lap left out, count shown)."
        " Lap gains average only the episodes that completed a lap: read them with the"
        " completion fraction.",
        "",
        lap_markdown(laps),
        "## Reward (the training signal)",
        "",
        "Improvement = episode return − the prior's return from the same start. 'all-episode"
        " std' is over all episodes of all seeds (the paper's variance).",
        "",
        stats.summary_markdown(summary),
        "## Answers",
        "",
        *[f"- {line}" for line in answers(laps, summary, cols, cfg.mixing.warmup_episodes)],
        "",
    ]
    return "\n".join(lines)


def _run_sweep(cfg, out_dir: Path, argv) -> None:
    from corerl_jax import sweep as sweep_lib

    out = sweep_lib.run(cfg)
    sweep_lib.write_outputs(out, out_dir, argv)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", default="configs/racecar_ddpg_cpu.yaml")
    p.add_argument("--seeds", type=int, default=None, help="default: the config's")
    p.add_argument("--episodes", type=int, default=None, help="default: the config's")
    p.add_argument("--out", type=Path, default=Path("runs/reproduce_racecar"))
    p.add_argument("--results", type=Path, default=None,
                   help="report on this sweep output directory instead of running the sweep")
    p.add_argument("--report", type=Path, default=Path("benchmarks/reports"))
    p.add_argument("--host-devices", type=int, default=None)
    p.add_argument("--smoke", action="store_true", help="the tests' tiny sizes (networks,"
                   " buffer, episodes): seconds, to check the script, not the study")
    args = p.parse_args(argv)

    if args.results is not None:
        res_dir = args.results
        cfg = config_lib.validate(config_lib.from_dict(
            json.loads((res_dir / "config.json").read_text())))
    else:
        cfg = config_lib.load(args.config)
        cfg = common.smoke_sized(cfg) if args.smoke else cfg
        sweep = dataclasses.replace(cfg.sweep, seeds=args.seeds or cfg.sweep.seeds,
                                    episodes=args.episodes or cfg.sweep.episodes)
        cfg = config_lib.validate(dataclasses.replace(cfg, sweep=sweep))
        res_dir = args.out
        _run_sweep(cfg, res_dir, argv)
    meta = json.loads((res_dir / "meta.json").read_text())
    meta.setdefault("config_path", meta.get("argv", ["?"])[0] if args.results is not None
                    else args.config)
    cols = results.read_csv(res_dir / "results.csv")
    args.report.mkdir(parents=True, exist_ok=True)
    figures = []
    for name in ("improvement.png", "lambda_tradeoff.png"):
        if (res_dir / name).is_file():
            shutil.copyfile(res_dir / name, args.report / f"{PREFIX}{name}")
            figures.append(f"{PREFIX}{name}")
    plot_laps(cols, args.report / f"{PREFIX}{LAP_PNG}")
    figures.insert(0, f"{PREFIX}{LAP_PNG}")
    command = "python benchmarks/studies/reproduce_racecar.py " + " ".join(argv or sys.argv[1:])
    text = report(cfg, meta, cols, command.strip(), figures)
    path = args.report / "racecar.md"
    write_report(path, text)
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
