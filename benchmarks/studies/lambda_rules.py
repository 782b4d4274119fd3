"""The λ rules against the fixed λs: one study, every rule a variant of one program.

    python benchmarks/studies/lambda_rules.py [--config configs/cartpole_ddpg_cpu.yaml]
        [--rules paper,scaled,certified] [--seed 2027] [--out runs/lambda_rules]
        [--report benchmarks/reports] [--reuse] [--quick]

Runs the config's fixed λs plus one adaptive variant per rule (``sweep.rules``) on fresh
seeds (``sweep.seed``, 2027 by default: a seed no other study uses), then writes
``lambda_rules.md``: per variant its final improvement with the 95 % interval of
``summary.csv``, its rank among all variants, its λ saturation share (``lam_sat_frac``
over the final 10 % of episodes) and, with a certified variant in the grid, the share of
steps inside λ_floor's certified set, inside it from the first step there, and in the safe
set (``cert_set_frac``, ``cert_kept_frac``, ``safe_set_frac``, over all episodes). The
report also lists the issue's studies this run does not cover, each with its command.
``--quick``: the tests' tiny sizes (``common.smoke_sized``), seconds, to check the script,
not the study.
"""

from __future__ import annotations

import sys
from pathlib import Path

if __name__ == "__main__":  # run as a file: import `benchmarks` from the repo root
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import argparse
import csv
import dataclasses

import numpy as np

from benchmarks import common
from benchmarks.studies.reproduce_car_following import same_sweep
from benchmarks.studies.reproduce_cartpole_ddpg import write_report
from corerl_jax import config as config_lib
from corerl_jax import sweep as sweep_lib
from corerl_jax.outputs import results

CONFIG = "configs/cartpole_ddpg_cpu.yaml"
RULES = "paper,scaled,certified"
SEED = 2027
FINAL = 0.1  # the last 10 % of episodes, as summary.csv's final_mean
SCRIPT = "python benchmarks/studies/lambda_rules.py"
# The other studies: (what, the config, rules that apply there)
OTHER_STUDIES = (
    ("cartpole DDPG, 1500 episodes", "configs/cartpole_ddpg_paper_budget_cpu.yaml", RULES),
    ("cartpole PPO", "configs/cartpole_ppo_cpu.yaml", RULES),
    ("cartpole TRPO", "configs/cartpole_trpo_cpu.yaml", RULES),
    ("car-following, generated traffic", "configs/car_following_ddpg_cpu.yaml", "paper,scaled"),
    ("car-following, real traffic (OpenACC)", "configs/car_following_ddpg_openacc_cpu.yaml",
     "paper,scaled"),
    ("the racecar", "configs/racecar_ddpg_cpu.yaml", "paper,scaled"),
)


def run_or_reuse(cfg, out_dir: Path, reuse: bool) -> None:
    """Run ``cfg``'s sweep into ``out_dir`` unless ``--reuse`` finds it finished there."""
    if reuse and same_sweep(out_dir, cfg):
        print(f"== reusing {out_dir}")
        return
    print(f"== running {out_dir}", flush=True)
    sweep_lib.write_outputs(sweep_lib.run(cfg), out_dir, None, figures=False)


def rows(out_dir: Path) -> list[dict]:
    """Per variant (summary.csv's order): final improvement and its interval, rank, λ
    saturation over the final window, set shares over all episodes (NaN where absent)."""
    with open(out_dir / "summary.csv") as f:
        summary = list(csv.DictReader(f))
    c = results.read_csv(out_dir / "results.csv")
    last = c["episode"].max()
    final = c["episode"] >= last + 1 - max(1, round(FINAL * (last + 1)))
    order = sorted(summary, key=lambda r: -float(r["final_mean"]))
    out = []
    for r in summary:
        m = c["variant"] == r["variant"]

        def mean(key, where, m=m):
            return float(np.nanmean(c[key][m & where])) if key in c else float("nan")

        out.append({
            "variant": r["variant"], "mode": r["lam_mode"],
            "final": float(r["final_mean"]), "low": float(r["final_mean_low"]),
            "high": float(r["final_mean_high"]), "rank": order.index(r) + 1,
            "sat": mean("lam_sat_frac", final) if r["lam_mode"] == "adaptive" else float("nan"),
            "cert": mean("cert_set_frac", np.ones_like(m)),
            "safe": mean("safe_set_frac", np.ones_like(m)),
            "kept": mean("cert_kept_frac", np.ones_like(m))})
    return out


def _pct(x: float) -> str:
    return "–" if x != x else f"{100 * x:.1f} %"


def table(rs: list[dict]) -> list[str]:
    f = results.format_number
    lines = ["| variant | final improvement [95 % interval] | rank | λ saturation (final) |"
             " steps in λ_floor's certified set | of those from the first inside |"
             " steps in the safe set |",
             "|---|---:|---:|---:|---:|---:|---:|"]
    for r in rs:
        lines.append(f"| {r['variant']} | {f(r['final'])} [{f(r['low'])}, {f(r['high'])}] |"
                     f" {r['rank']} of {len(rs)} | {_pct(r['sat'])} | {_pct(r['cert'])} |"
                     f" {_pct(r['kept'])} | {_pct(r['safe'])} |")
    return lines


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", default=CONFIG)
    p.add_argument("--rules", default=RULES)
    p.add_argument("--seed", type=int, default=SEED)
    p.add_argument("--out", type=Path, default=Path("runs/lambda_rules"))
    p.add_argument("--report", type=Path, default=Path("benchmarks/reports"))
    p.add_argument("--reuse", action="store_true")
    p.add_argument("--quick", action="store_true", help="the tests' tiny sizes: seconds, to"
                   " check the script, not the study")
    args = p.parse_args(argv)
    cfg = config_lib.load(args.config)
    if args.quick:
        cfg = common.smoke_sized(cfg)
    rules = tuple(x for x in args.rules.split(",") if x)
    cfg = config_lib.validate(dataclasses.replace(
        cfg, sweep=dataclasses.replace(cfg.sweep, rules=rules, seed=args.seed)))
    run_or_reuse(cfg, args.out, args.reuse)
    rs = rows(args.out)
    command = f"{SCRIPT} " + " ".join(argv if argv is not None else sys.argv[1:])
    lines = [
        "# The λ rules against the fixed λs",
        "",
        f"Produced by `{command.strip()}`: `{args.config}`, {cfg.sweep.seeds} seeds from"
        f" `sweep.seed: {args.seed}` (no other study uses it), {cfg.sweep.episodes} episodes,"
        f" fixed λ ∈ {{{', '.join(f'{x:g}' for x in cfg.sweep.lams)}}} and the rules"
        f" {', '.join(f'`{x}`' for x in rules)} (docs/lambda_rules.md), all in one compiled"
        " program on paired seeds. Final = the mean over seeds of each seed's mean"
        " improvement over the last 10 % of episodes, with its 95 % bootstrap interval"
        " (summary.csv); rank among all variants by it. λ saturation: the share of steps at"
        " λ ≥ 0.9 λ_max over the final window (adaptive variants). The set shares: over all"
        " episodes, with the certified set as a polytope inside λ_floor's zonotope (a lower"
        " bound); \"from the first inside\" counts only the steps from an episode's first"
        " step inside the set, which is what the certificate (invariance) promises; episodes"
        " start outside it (docs/results.md, docs/lambda_rules.md).",
        "",
        *table(rs),
        "",
        "## Studies not yet run",
        "",
        "Each with its command (same seed and rules). The certified rule is left out where its"
        " certificate has not been checked (car-following, racecar: where there is none, the"
        " rule is refused in one line before anything compiles):",
        "",
        *[f"- {what}: `{SCRIPT} --config {path} --rules {r} --out runs/lambda_rules_"
          f"{Path(path).stem}`" for what, path, r in OTHER_STUDIES],
        "- the prior-quality rows: `python -m corerl_jax.sweep configs/cartpole_ddpg_cpu.yaml"
        f" --rules {RULES} --grid prior.model_error=0,2.5 --seed {SEED}`",
    ]
    args.report.mkdir(parents=True, exist_ok=True)
    path = args.report / "lambda_rules.md"
    write_report(path, "\n".join(lines))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
