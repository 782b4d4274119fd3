"""Reproduce the paper's cartpole DDPG study (Fig. 3) on the CPU default config.

    python benchmarks/studies/reproduce_cartpole_ddpg.py [--config configs/cartpole_ddpg_cpu.yaml]
        [--seeds 6] [--out runs/reproduce_cartpole_ddpg] [--report benchmarks/reports]

Runs the sweep (at least 6 seeds, lambda in {0, 1, 2, 4, 8, 16} plus adaptive), writes the
full results to ``--out`` and ``cartpole_ddpg.md`` plus its two figures to ``--report``.
Every statement in the report's answers is computed from the results, not written in.
Text below the ``DISCUSSION_MARKER`` line of an existing report (the hand-written
comparison with the paper) is kept when the report is regenerated.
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
import shutil

import numpy as np

from corerl_jax import config as config_lib
from corerl_jax import sweep as sweep_lib
from corerl_jax.outputs import results, stats
from corerl_jax.variants import split

PAPER_LAMS = (0.0, 1.0, 2.0, 4.0, 8.0, 16.0)
DISCUSSION_MARKER = "<!-- hand-written discussion below: kept when this report is regenerated -->"


def paper_grid(cfg, lams=PAPER_LAMS, seeds=None, episodes=None):
    """``cfg`` widened to the paper's grid: its lambdas plus ``lams``, adaptive on, at least 6
    seeds (or ``seeds``), ``episodes`` if given; validated."""
    sweep = dataclasses.replace(cfg.sweep, seeds=seeds or max(cfg.sweep.seeds, 6),
                                lams=tuple(sorted(set(cfg.sweep.lams) | set(lams))),
                                adaptive=True, episodes=episodes or cfg.sweep.episodes)
    return config_lib.validate(dataclasses.replace(cfg, sweep=sweep))


def write_report(path: Path, text: str, marker: str = DISCUSSION_MARKER) -> None:
    """Write a generated report, keeping the hand-written text below ``marker``."""
    old = path.read_text() if path.exists() else ""
    discussion = old.split(marker, 1)[1] if marker in old else "\n"
    path.write_text(text + "\n" + marker + discussion)


def _fmt(x: float) -> str:
    return results.format_number(x)


def _name(a: dict) -> str:
    """A variant's name at the start of a sentence (``Adaptive``)."""
    name = str(a["variant"])
    return name[:1].upper() + name[1:]


def answers(summary: list[dict]) -> list[str]:
    """The report's questions, answered from the summary rows."""
    fixed, adaptive = split(summary)
    lines = []
    stds = [r["all_episode_std"] for r in fixed]
    lams = [r["lam"] for r in fixed]
    falls = all(b <= a for a, b in itertools.pairwise(stds))
    n_drops = sum(b <= a for a, b in itertools.pairwise(stds))
    lines.append(
        "**Does the variance across seeds fall as λ grows?** "
        + ("Yes, monotonically" if falls else f"Mostly ({n_drops} of {len(stds) - 1} steps)")
        + ": the std of the improvement over all episodes of all runs is "
        + ", ".join(f"{_fmt(s)} (λ={lam:g})" for lam, s in zip(lams, stds, strict=True))
        + ". The std of the final performance across seeds: "
        + ", ".join(f"{_fmt(r['final_std_across_seeds'])} (λ={r['lam']:g})" for r in fixed)
        + "."
    )
    finals = np.array([r["final_mean_improvement"] for r in fixed])
    best = int(np.argmax(finals))
    interior = 0 < best < len(fixed) - 1
    lines.append(
        "**Is an intermediate λ best?** "
        + (
            f"Yes: λ = {lams[best]:g} has the best final mean improvement ({_fmt(finals[best])})"
            if interior
            else f"No: the best fixed λ is at the edge of the grid, λ = {lams[best]:g}"
            f" ({_fmt(finals[best])})"
        )
        + "; final mean improvement (last 10% of episodes, mean over seeds): "
        + ", ".join(f"{_fmt(f)} (λ={lam:g})" for lam, f in zip(lams, finals, strict=True))
        + "."
    )
    for a in adaptive:
        rank = 1 + int(np.sum(finals > a["final_mean_improvement"]))
        lines.append(
            f"**Is adaptive λ among the best?** {_name(a)} (λ_max = {a['lam_max']:g}) reaches"
            f" {_fmt(a['final_mean_improvement'])} ± {_fmt(a['final_std_across_seeds'])}"
            f" (mean λ used {_fmt(a['lam_mean'])}), rank {rank} of {len(fixed) + 1} variants;"
            f" its all-episode std is {_fmt(a['all_episode_std'])}."
        )
    beats = [f"λ={r['lam']:g}" for r in fixed if r["final_mean_improvement"] > 0]
    lines.append(
        "**Which variants end above the prior?** "
        + (", ".join(beats) if beats else "none of the fixed λ")
        + "".join(f" and {a['variant']}" for a in adaptive if a["final_mean_improvement"] > 0)
        + "."
    )
    if "mean_max_abs_theta" in fixed[0]:
        lines.append(
            "**Maximum deviation during learning (paper Fig. 4's quantity).** Mean over"
            " episodes of the episode's max |θ| (rad): "
            + ", ".join(f"{_fmt(r['mean_max_abs_theta'])} (λ={r['lam']:g})" for r in fixed)
            + "; the largest over all training episodes: "
            + ", ".join(f"{_fmt(r['max_max_abs_theta'])} (λ={r['lam']:g})" for r in fixed)
            + "."
        )
    return lines


def report(cfg, out: sweep_lib.SweepOutput, cols: dict, fig_dir: Path, command: str) -> str:
    summary = stats.summarize(cols)
    meta = sweep_lib.meta(out)
    d, s, m = cfg.ddpg, cfg.sweep, cfg.mixing
    lines = [
        "# CORE-RL DDPG on the cartpole: reproduction of the paper's Fig. 3 (CPU default)",
        "",
        f"Produced by `{command}` (this file is regenerated by it).",
        "",
        f"- Config: `{s.seeds}` seeds × λ ∈ {{{', '.join(f'{x:g}' for x in s.lams)}}}"
        + (f" + adaptive (λ_max {m.lam_max:g}, C {m.lam_c:g}, λ = {m.lam_warmup:g} for the"
           f" first {m.warmup_episodes} episodes)" if s.adaptive else "")
        + f", {s.episodes} episodes of 100 steps, networks {d.hidden[0]}-{d.hidden[1]},"
        f" lr {d.actor_lr:g}/{d.critic_lr:g}, γ {d.gamma:g}, τ {d.tau:g}, batch {d.batch_size},"
        f" OU σ {d.noise_sigma:g}, prior `{cfg.prior.kind}` (crude model, docs/priors.md).",
        f"- Machine: {meta['device']['used']} × {meta['device']['platform']} device(s),"
        f" {meta['host']['cores']} cores; jax {meta['versions']['jax']}.",
        f"- Time: compile {out.compile_seconds:.1f} s, run {out.run_seconds:.1f} s,"
        f" {meta['env_steps_per_second']:,.0f} env steps/s for all"
        f" {out.metrics['improvement'].shape[0] * out.metrics['improvement'].shape[1]} runs"
        " together.",
        "",
        "![improvement](cartpole_ddpg_improvement.png)",
        "",
        "![lambda tradeoff](cartpole_ddpg_lambda_tradeoff.png)",
        "",
        "## Per variant",
        "",
        "Final = the last 10% of episodes. ± is the std across seeds of each seed's final"
        " mean; 'all-episode std' is the std of the improvement over all episodes of all"
        " seeds (the paper's variance).",
        "",
        stats.summary_markdown(summary),
        "",
        "## Answers",
        "",
        *[f"- {line}" for line in answers(summary)],
        "",
    ]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", default="configs/cartpole_ddpg_cpu.yaml")
    p.add_argument("--seeds", type=int, default=None, help="at least 6 (default: the config's)")
    p.add_argument("--episodes", type=int, default=None)
    p.add_argument("--out", type=Path, default=Path("runs/reproduce_cartpole_ddpg"))
    p.add_argument("--report", type=Path, default=Path("benchmarks/reports"))
    p.add_argument("--host-devices", type=int, default=None)
    args = p.parse_args(argv)

    cfg = paper_grid(config_lib.load(args.config), seeds=args.seeds, episodes=args.episodes)

    out = sweep_lib.run(cfg)
    sweep_lib.write_outputs(out, args.out, argv)
    args.report.mkdir(parents=True, exist_ok=True)
    for name in ("improvement.png", "lambda_tradeoff.png"):
        shutil.copyfile(args.out / name, args.report / f"cartpole_ddpg_{name}")
    cols = results.read_csv(args.out / "results.csv")
    command = ("python benchmarks/studies/reproduce_cartpole_ddpg.py "
               + " ".join(argv or sys.argv[1:]))
    text = report(cfg, out, cols, args.report, command.strip())
    write_report(args.report / "cartpole_ddpg.md", text)
    print(f"wrote {args.report / 'cartpole_ddpg.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
