r"""Tables of benchmarks/reports/brax_tasks.md from the two brax sweeps.

    python -m corerl_jax.sweep configs/inverted_pendulum_ddpg_cpu.yaml \
        --out runs/brax_inverted_pendulum
    python -m corerl_jax.sweep configs/inverted_double_pendulum_ddpg_cpu.yaml \
        --out runs/brax_inverted_double_pendulum
    python benchmarks/studies/brax_tasks.py runs/brax_inverted_pendulum \
        runs/brax_inverted_double_pendulum

prints, per run directory, the summary table (``stats.summarize``), the answers to the
paper's questions (``reproduce_cartpole_ddpg.answers``) and the timings of ``meta.json``,
and copies its two figures to ``benchmarks/reports/brax_tasks_<env>_*.png``. With
``--out DIR`` the figures go to DIR instead, beside ``DIR/brax_tasks.md`` (what is printed).
"""

from __future__ import annotations

import argparse
import json
import shutil
import sys
from pathlib import Path

if __name__ == "__main__":  # run as a file: import `benchmarks` from the repo root
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import numpy as np

from benchmarks import common
from benchmarks.studies.reproduce_cartpole_ddpg import answers
from corerl_jax.outputs import results, stats


def section(run_dir: Path, prefix: str = "brax_tasks", out: Path = common.REPORTS) -> str:
    """Markdown of one sweep: table, answers, prior-relative numbers, timings; its figures
    are copied to ``out/<prefix>_<env>_*.png`` (default: ``benchmarks/reports``)."""
    cols = results.read_csv(run_dir / "results.csv")
    meta = json.loads((run_dir / "meta.json").read_text())
    env = str(cols["env"][0])
    summary = stats.summarize(cols)
    lines = [f"### {env}", "", stats.summary_markdown(summary), ""]
    lines += [f"- {a}" for a in answers(summary)]
    prior = np.unique(np.round(cols["prior_return"], 3))
    lines.append(f"- Prior alone: return {prior.min():g} to {prior.max():g} per episode"
                 f" (mean {np.mean(cols['prior_return']):.2f}).")
    ret = {r["variant"]: r["final_mean_return"] for r in summary}
    lines.append("- Final mean return (last 10% of episodes): "
                 + ", ".join(f"{k} {v:.1f}" for k, v in ret.items()) + ".")
    lines.append(f"- Time: compile {meta['compile_seconds']:.0f} s, run"
                 f" {meta['run_seconds']:.0f} s, {meta['env_steps_per_second']:,.0f} env"
                 f" steps/s for all {len(summary) * summary[0]['n_seeds']} runs together.")
    out.mkdir(parents=True, exist_ok=True)
    for fig in ("improvement", "lambda_tradeoff"):
        src = run_dir / f"{fig}.png"
        if src.exists():
            shutil.copy(src, out / f"{prefix}_{env}_{fig}.png")
            lines.append(f"\n![{env} {fig}]({prefix}_{env}_{fig}.png)")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Print the sections of the given run directories."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run_dirs", nargs="+", type=Path)
    p.add_argument("--out", type=Path, help="the figures and brax_tasks.md go here")
    args = p.parse_args(argv)
    with common.tee(args.out, "brax_tasks.md"):
        for d in args.run_dirs:
            print(section(d, out=args.out or common.REPORTS))
            print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
