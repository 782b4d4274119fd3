"""Which difference from the original DDPG loop moves adaptive λ? Cartpole, paper's budget.

    python benchmarks/studies/reproduce_loop_options.py [--out runs/loop_study] [--reuse]
        [--no-ablations] [--report benchmarks/reports]

Runs (or, with ``--reuse``, reads finished sweeps whose ``config.json`` is the one this
script would run) the full grid (6 seeds x λ ∈ {0, 1, 2, 4, 8, 16} + adaptive, 1500
episodes, 64-64 networks) twice:

- ``paper_budget``: this project's default loop (``configs/cartpole_ddpg_paper_budget_cpu.yaml``);
- ``reference``: the original's loop (``configs/cartpole_ddpg_reference_cpu.yaml``);

then, unless ``--no-ablations``, the adaptive variant alone (6 seeds) with ONE of the
original's options switched on over the default loop, to tell which one matters:
``time_limit: terminal``, ``noise_reset: never``, and the two boundaries together
(``train_start: more_than_batch``, ``warmup_episodes: 51``). Writes
``ddpg_loop_options.md`` (every number computed from the results) and ``lambda.png`` per
sweep as ``ddpg_loop_options_<name>_lambda.png``. ``--smoke``: the sweeps at the tests'
tiny sizes (``common.smoke_sized``), one ablation, seconds.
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

import numpy as np

from benchmarks import common
from benchmarks.studies.reproduce_car_following import same_sweep
from benchmarks.studies.reproduce_cartpole_ddpg import write_report
from corerl_jax import config as config_lib
from corerl_jax import sweep as sweep_lib
from corerl_jax.mixing import MOVED_TO_MIXING
from corerl_jax.outputs import plot, results

CONFIGS = {"paper_budget": "configs/cartpole_ddpg_paper_budget_cpu.yaml",
           "reference": "configs/cartpole_ddpg_reference_cpu.yaml"}
ABLATIONS = {  # one of the original's options on top of the default loop
    "time_limit_terminal": {"time_limit": "terminal"},
    "noise_never_reset": {"noise_reset": "never"},
    "boundaries": {"train_start": "more_than_batch", "warmup_episodes": 51},
}
FINAL = 0.1  # the last 10% of episodes


def run_or_reuse(cfg, out_dir: Path, reuse: bool) -> dict:
    """The results columns of ``cfg``'s sweep in ``out_dir`` (run unless reusable)."""
    if not (reuse and same_sweep(out_dir, cfg)):
        print(f"== running {out_dir}", flush=True)
        sweep_lib.write_outputs(sweep_lib.run(cfg), out_dir, None)
    else:
        print(f"== reusing {out_dir}")
    return results.read_csv(out_dir / "results.csv")


def per_variant(cols: dict) -> dict[str, dict]:
    """Per variant: final improvement (mean, std over seeds), all-episode std, and what
    adaptive λ saw (mean λ, |δ|, saturated share) over the final window."""
    c = {k: np.asarray(v) for k, v in cols.items()}
    last = c["episode"].max()
    final = c["episode"] >= last + 1 - max(1, round(FINAL * (last + 1)))
    out = {}
    for v in dict.fromkeys(c["variant"]):
        m = c["variant"] == v
        seeds = np.unique(c["seed"][m])
        per_seed = np.array([c["improvement"][m & final & (c["seed"] == s)].mean()
                             for s in seeds])
        row = {"final": per_seed.mean(), "final_std": per_seed.std(),
               "all_std": c["improvement"][m].std(), "per_seed": per_seed,
               "lam": c["lam_mean"][m & final].mean()}
        for k in ("td_abs_mean", "lam_sat_frac"):
            row[k] = c[k][m & final].mean() if k in c else float("nan")
        out[str(v)] = row
    return out


def rank_of(rows: dict, name: str) -> int:
    """1-based rank of ``name`` by final improvement among all variants."""
    order = sorted(rows, key=lambda v: -rows[v]["final"])
    return order.index(name) + 1


def _f(x: float) -> str:
    return results.format_number(float(x))


def grid_table(rows_by: dict[str, dict]) -> list[str]:
    names = list(rows_by)
    lines = ["| variant | " + " | ".join(f"{n}: final (± std over seeds)" for n in names)
             + " | " + " | ".join(f"{n}: all-episode std" for n in names) + " |",
             "|---|" + "---:|" * (2 * len(names))]
    for v in rows_by[names[0]]:
        lines.append(f"| {v} | " + " | ".join(
            f"{_f(rows_by[n][v]['final'])} ± {_f(rows_by[n][v]['final_std'])}" for n in names)
            + " | " + " | ".join(_f(rows_by[n][v]["all_std"]) for n in names) + " |")
    return lines


def adaptive_table(adaptive: dict[str, dict], ranks: dict[str, str]) -> list[str]:
    lines = ["| loop | adaptive final (± std) | per seed | rank | mean λ (final) |"
             " mean abs TD error (final) | steps at λ ≥ 0.9 λ_max (final) |",
             "|---|---:|---|---:|---:|---:|---:|"]
    for name, r in adaptive.items():
        seeds = ", ".join(_f(x) for x in r["per_seed"])
        lines.append(f"| {name} | {_f(r['final'])} ± {_f(r['final_std'])} | {seeds} |"
                     f" {ranks.get(name, '–')} | {_f(r['lam'])} | {_f(r['td_abs_mean'])} |"
                     f" {100 * r['lam_sat_frac']:.1f} % |")
    return lines


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=Path("runs/loop_study"))
    p.add_argument("--report", type=Path, default=Path("benchmarks/reports"))
    p.add_argument("--reuse", action="store_true")
    p.add_argument("--no-ablations", action="store_true")
    p.add_argument("--host-devices", type=int, default=None)
    p.add_argument("--smoke", action="store_true", help="the tests' tiny sizes (networks,"
                   " buffer, episodes): seconds, to check the script, not the study")
    args = p.parse_args(argv)
    load = common.smoke_sized if args.smoke else (lambda cfg: cfg)
    args.report.mkdir(parents=True, exist_ok=True)
    command = ("python benchmarks/studies/reproduce_loop_options.py "
               + " ".join(argv or sys.argv[1:]))
    rows, figures = {}, []
    for name, path in CONFIGS.items():
        cols = run_or_reuse(load(config_lib.load(path)), args.out / name, args.reuse)
        rows[name] = per_variant(cols)
        fig = f"ddpg_loop_options_{name}_lambda.png"
        plot.plot_lambda(cols, args.report / fig)
        figures.append(fig)
    adaptive = {n: r["adaptive"] for n, r in rows.items()}
    ranks = {n: f"{rank_of(r, 'adaptive')} of {len(r)}" for n, r in rows.items()}
    if not args.no_ablations:
        base = load(config_lib.load(CONFIGS["paper_budget"]))
        # --smoke: the one ablation that sets both the learner's and the mixing section's
        for name, change in ({"boundaries": ABLATIONS["boundaries"]} if args.smoke
                             else ABLATIONS).items():
            mixing = {k: v for k, v in change.items() if k in MOVED_TO_MIXING}
            own = {k: v for k, v in change.items() if k not in mixing}
            cfg = config_lib.validate(dataclasses.replace(
                base, ddpg=base.ddpg.replace(**own), mixing=base.mixing.replace(**mixing),
                sweep=dataclasses.replace(base.sweep, lams=(), adaptive=True)))
            adaptive[f"default + {name}"] = per_variant(
                run_or_reuse(cfg, args.out / f"ablation_{name}", args.reuse))["adaptive"]
    lines = [
        "# The original's DDPG loop against this project's: what moves adaptive λ (cartpole)",
        "",
        f"Produced by `{command.strip()}`; configs `{CONFIGS['paper_budget']}` (default loop)"
        f" and `{CONFIGS['reference']}` (the original's loop: time limit stored as terminal,"
        " OU noise never reset, updates once the buffer holds more than a batch, the adaptive"
        " rule on with `i > 50`). 6 seeds x λ ∈ {0, 1, 2, 4, 8, 16} + adaptive (λ_max 15,"
        " C 0.3), 1500 episodes of 100 steps, 64-64 networks, H∞ prior. Final = the last 10 %"
        " of episodes. The options: docs/learners.md.",
        "",
        "## The whole grid, both loops",
        "",
        *grid_table(rows),
        "",
        "## Adaptive λ: both loops, and one option of the original's at a time",
        "",
        "The ablation rows run the adaptive variant alone (same seeds, so the same initial"
        " networks and states as its row in the full grids) on the default loop with one"
        " option switched to the original's.",
        "",
        *adaptive_table(adaptive, ranks),
        "",
        *[f"![{f}]({f})\n" for f in figures],
    ]
    path = args.report / "ddpg_loop_options.md"
    write_report(path, "\n".join(lines))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
