"""The λ rules against the fixed λs: every study, every rule a variant of one program.

    python benchmarks/studies/lambda_rules.py [--config configs/cartpole_ddpg_cpu.yaml]
        [--rules paper,scaled,certified] [--prior-option model_error=0] [--seed 2027]
        [--seeds N] [--episodes N] [--out runs/lambda_rules_<study>]
        [--report benchmarks/reports] [--reuse] [--render] [--quick]

Runs one study: the config's fixed λs plus one adaptive variant per rule (``sweep.rules``)
on fresh seeds (``sweep.seed``, 2027 by default: a seed no other study uses). Its table
(per variant: the final improvement with the 95 % interval of ``summary.csv``, the rank
among all variants, the mean λ and the λ saturation share over the final 10 % of episodes
and, with a certified variant, the shares of steps inside λ_floor's certified set, inside it from an
episode's first step there, and in the safe set) is stored under the study's name in
``lambda_rules.json`` beside the report, with the command, sizes, times and the load; then
``lambda_rules.md`` is rendered from every stored study, one section each, with the
studies of :data:`STUDIES` not yet stored listed with their commands. ``--render`` only
re-renders; ``--reuse`` reads a finished sweep in ``--out`` instead of running it.
``--quick``: the tests' tiny sizes (``common.smoke_sized``), seconds, stored under a name
of its own: it checks the script, not the study.
"""

from __future__ import annotations

import sys
from pathlib import Path

if __name__ == "__main__":  # run as a file: import `benchmarks` from the repo root
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import argparse
import csv
import dataclasses
import json
import os
import threading
import time

import numpy as np

from benchmarks import common
from benchmarks.studies.reproduce_car_following import same_sweep
from benchmarks.studies.reproduce_cartpole_ddpg import write_report
from corerl_jax import config as config_lib
from corerl_jax import sweep as sweep_lib
from corerl_jax.outputs import results

CONFIG = "configs/cartpole_ddpg_cpu.yaml"
RULES = "paper,scaled,certified"
UNCERTIFIED = "paper,scaled"  # where no certificate has been checked
SEED = 2027
FINAL = 0.1  # the last 10 % of episodes, as summary.csv's final_mean
SCRIPT = "python benchmarks/studies/lambda_rules.py"
STORE = "lambda_rules.json"


@dataclasses.dataclass(frozen=True)
class Study:
    """One of the issue's studies: its title, config, rules and prior options."""

    title: str
    config: str
    rules: str = RULES
    prior_options: tuple[tuple[str, float], ...] = ()

    @property
    def key(self) -> str:
        return study_key(self.config, self.prior_options)

    def command(self) -> str:
        opts = "".join(f" --prior-option {k}={v:g}" for k, v in self.prior_options)
        return f"{SCRIPT} --config {self.config} --rules {self.rules}{opts}"


# Every study of the issue, in the report's order.
STUDIES = (
    Study("cartpole DDPG, 400 episodes", CONFIG),
    Study("cartpole DDPG, 1500 episodes", "configs/cartpole_ddpg_paper_budget_cpu.yaml"),
    Study("cartpole DDPG, 400 episodes, prior's model error 0", CONFIG,
          prior_options=(("model_error", 0.0),)),
    Study("cartpole DDPG, 400 episodes, prior's model error 2.5", CONFIG, UNCERTIFIED,
          (("model_error", 2.5),)),
    Study("cartpole PPO", "configs/cartpole_ppo_cpu.yaml"),
    Study("cartpole TRPO", "configs/cartpole_trpo_cpu.yaml"),
    Study("car-following DDPG, generated traffic", "configs/car_following_ddpg_cpu.yaml",
          UNCERTIFIED),
    Study("car-following DDPG, real traffic (OpenACC)",
          "configs/car_following_ddpg_openacc_cpu.yaml", UNCERTIFIED),
    Study("the racecar (DDPG)", "configs/racecar_ddpg_cpu.yaml", UNCERTIFIED),
)


def study_key(config: str, prior_options=()) -> str:
    """A study's name in the store: the config's stem and its prior options."""
    return Path(config).stem + "".join(f"_{k}_{v:g}" for k, v in prior_options)


def parse_option(text: str) -> tuple[str, float]:
    key, sep, value = text.partition("=")
    try:
        if not (sep and key.strip()):
            raise ValueError
        return key.strip(), float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"--prior-option {text!r}: expected KEY=NUMBER (e.g. model_error=0)") from None


class LoadSampler:
    """The 1-minute load average every ``every`` seconds while a study runs (the machine is
    shared: its times are read with the load beside them)."""

    def __init__(self, every: float = 30.0):
        self.every, self.samples = every, [os.getloadavg()[0]]
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        while not self._stop.wait(self.every):
            self.samples.append(os.getloadavg()[0])

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        self.samples.append(os.getloadavg()[0])

    def summary(self) -> dict:
        s = self.samples
        return {"min": min(s), "mean": float(np.mean(s)), "max": max(s)}


def run_or_reuse(cfg, out_dir: Path, reuse: bool) -> dict | None:
    """Run ``cfg``'s sweep into ``out_dir`` unless ``--reuse`` finds it finished there; the
    run's wall seconds and load (None when reused)."""
    if reuse and same_sweep(out_dir, cfg):
        print(f"== reusing {out_dir}")
        return None
    print(f"== running {out_dir}", flush=True)
    start = time.monotonic()
    with LoadSampler() as load:
        sweep_lib.write_outputs(sweep_lib.run(cfg), out_dir, None, figures=False)
    return {"wall_seconds": time.monotonic() - start, "load_1min": load.summary()}


def _nan(x: float) -> float | None:
    return None if x != x else x


def rows(out_dir: Path) -> list[dict]:
    """Per variant (summary.csv's order): final improvement and its interval, rank, λ
    saturation over the final window, set shares over all episodes (None where absent)."""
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
            "sat": _nan(mean("lam_sat_frac", final) if r["lam_mode"] == "adaptive"
                        else float("nan")),
            "lam_mean": _nan(mean("lam_mean", final) if r["lam_mode"] == "adaptive"
                             else float("nan")),
            "cert": _nan(mean("cert_set_frac", np.ones_like(m))),
            "safe": _nan(mean("safe_set_frac", np.ones_like(m))),
            "kept": _nan(mean("cert_kept_frac", np.ones_like(m))),
            **kept_pooled(c, m)})
    return out


def kept_pooled(c: dict, m: np.ndarray) -> dict:
    """Over the steps (not the episodes) from each episode's first step inside the set: the
    share inside, and the share of episodes that entered the set. An episode's steps from
    its first inside are its steps inside over ``cert_kept_frac``; every episode of one
    study has the same length (the cartpole never terminates), so shares pool as sums."""
    if "cert_kept_frac" not in c:
        return {"kept_steps": None, "entered": None}
    inside, kept = c["cert_set_frac"][m], c["cert_kept_frac"][m]
    entered = inside > 0
    return {"kept_steps": _nan(float(inside[entered].sum() / (inside[entered]
                                                               / kept[entered]).sum())
                               if entered.any() else float("nan")),
            "entered": float(entered.mean())}


def _pct(x: float | None) -> str:
    return "–" if x is None else f"{100 * x:.1f} %"


def table(rs: list[dict]) -> list[str]:
    f = results.format_number
    lines = ["| variant | final improvement [95 % interval] | rank | mean λ (final) |"
             " λ saturation (final) | steps in λ_floor's certified set |"
             " of those from the first inside | steps in the safe set |",
             "|---|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rs:
        lam = r.get("lam_mean")
        lines.append(f"| {r['variant']} | {f(r['final'])} [{f(r['low'])}, {f(r['high'])}] |"
                     f" {r['rank']} of {len(rs)} | {'–' if lam is None else f'{lam:.2f}'} |"
                     f" {_pct(r['sat'])} | {_pct(r['cert'])} |"
                     f" {_pct(r['kept'])} | {_pct(r['safe'])} |")
    return lines


def _time_text(entry: dict) -> str:
    t, run = entry.get("meta", {}), entry.get("run")
    parts = [f"set-up {t.get('setup_seconds', 0):.0f} s, compile {t.get('compile_seconds', 0):.0f}"
             f" s, run {t.get('run_seconds', 0):.0f} s"]
    if run:
        load = run["load_1min"]
        parts.append(f"{run['wall_seconds'] / 60:.1f} min of wall clock at a 1-minute load of"
                     f" {load['min']:.1f}-{load['max']:.1f} (mean {load['mean']:.1f}) on the"
                     " shared 2 cores")
    else:
        parts.append("the load was not recorded")
    return "; ".join(parts)


def certified_lines(entry: dict) -> list[str]:
    """The issue's literal test, "≥ 99 % of steps inside λ_floor's certified set", both ways."""
    cert = next((r for r in entry["rows"] if r["variant"] == "adaptive_certified"), None)
    if cert is None or cert["cert"] is None:
        return []

    def met(x):
        return "met" if x is not None and x >= 0.99 else "not met"

    return [
        "",
        f"Certified rule, \"≥ 99 % of steps inside λ_floor's certified set\": over all steps"
        f" {_pct(cert['cert'])} ({met(cert['cert'])}); over the steps from each episode's"
        f" first step inside the set {_pct(cert['kept_steps'])} ({met(cert['kept_steps'])};"
        f" per episode, averaged: {_pct(cert['kept'])}), in the {_pct(cert['entered'])} of"
        " its episodes that entered the set."]


def section(entry: dict) -> list[str]:
    sizes = entry["sizes"]
    reduced = [f"{k} {sizes[k]} of the config's {sizes['config_' + k]}"
               for k in ("seeds", "episodes") if sizes[k] != sizes["config_" + k]]
    note = (" **Reduced**: " + ", ".join(reduced) + ".") if reduced else ""
    return [
        f"## {entry['title']}",
        "",
        f"Produced by `{entry['command']}`: `{entry['config']}`"
        + "".join(f", `prior.{k}: {v:g}`" for k, v in entry.get("prior_options", []))
        + f", {sizes['seeds']} seeds from `sweep.seed: {entry['seed']}`,"
        f" {sizes['episodes']} episodes, fixed λ ∈ {{{', '.join(f'{x:g}' for x in entry['lams'])}}}"
        f" and the rules {', '.join(f'`{x}`' for x in entry['rules'])}.{note}"
        f" Time: {_time_text(entry)}.",
        "",
        *table(entry["rows"]),
        *certified_lines(entry),
        "",
    ]


def _ranked(r: dict | None, n: int) -> str:
    if r is None:
        return "–"
    f = results.format_number
    return f"{r['rank']} of {n}: {f(r['final'])} [{f(r['low'])}, {f(r['high'])}]"


def overview(entries: list[dict]) -> list[str]:
    """One line per study: each rule's rank and final, and the best fixed λ's."""
    names = ("adaptive", "adaptive_scaled", "adaptive_certified")
    lines = ["| study | paper | scaled | certified | best fixed λ |",
             "|---|---|---|---|---|"]
    for e in entries:
        by = {r["variant"]: r for r in e["rows"]}
        fixed = min((r for r in e["rows"] if r["mode"] != "adaptive"),
                    key=lambda r: r["rank"], default=None)
        best = (f"{fixed['variant'].replace('lam=', 'λ = ')}, {_ranked(fixed, len(by))}"
                if fixed else "–")
        lines.append(f"| {e['title']} | "
                     + " | ".join(_ranked(by.get(v), len(by)) for v in names)
                     + f" | {best} |")
    return lines


def render(store: dict) -> str:
    studies = store["studies"]
    known = [s.key for s in STUDIES]
    order = [k for k in known if k in studies] + sorted(k for k in studies if k not in known)
    missing = [s for s in STUDIES if s.key not in studies]
    lines = [
        "# The λ rules against the fixed λs",
        "",
        f"Produced by `{SCRIPT}` once per study (each section names its command; `--render`"
        " rebuilds this file from `lambda_rules.json`). Every rule (`paper`, `scaled`,"
        " `certified`: docs/lambda_rules.md) runs as one more variant in the same compiled"
        f" program as the fixed λs, on paired fresh seeds (`sweep.seed: {SEED}`, used by no"
        " other study), each rule with its default constants. Final = the mean over seeds of"
        " each seed's mean improvement over the last 10 % of episodes, with its 95 % bootstrap"
        " interval (summary.csv); rank among all variants by it. Mean λ and λ saturation"
        " (the share of steps at λ ≥ 0.9 λ_max): over the final window (adaptive variants)."
        " The set shares"
        " (only where the certified rule runs: the cartpole with its H∞ prior): over all"
        " episodes, with the certified set as a polytope inside λ_floor's zonotope (a lower"
        " bound); \"from the first inside\" averages, over the episodes that entered the set,"
        " the share of an episode's steps inside it from its first step there, which is what"
        " the certificate (invariance) promises; episodes start outside it (docs/results.md,"
        " docs/lambda_rules.md). The certified rule is left out where no certificate has been"
        " checked (car-following, racecar, the unstable prior of model error 2.5): there the"
        " rule is refused in one line before anything compiles.",
        "",
    ]
    lines += ["## Across the studies", "", "Rank of n variants: final improvement [95 %"
              " interval], per rule and for the best fixed λ (the sections below have the"
              " rest).", "", *overview([studies[k] for k in order]), ""]
    for key in order:
        lines += section(studies[key])
    lines += ["## Studies not yet run", ""]
    lines += ([f"- {s.title}: `{s.command()}`" for s in missing] if missing
              else ["None: every study of the list above is stored."])
    return "\n".join(lines)


def load_store(path: Path) -> dict:
    return json.loads(path.read_text()) if path.exists() else {"studies": {}}


def entry_for(args, cfg, config_cfg, rules, run_info, old: dict | None) -> dict:
    meta = json.loads((args.out / "meta.json").read_text())
    if run_info is None and old:
        run_info = old.get("run")  # reused: keep the times and load of the run that made it
    return {
        "title": args.title, "command": args.command, "config": args.config,
        "prior_options": [list(x) for x in args.prior_option], "seed": args.seed,
        "rules": list(rules), "lams": [float(x) for x in cfg.sweep.lams],
        "sizes": {"seeds": cfg.sweep.seeds, "episodes": cfg.sweep.episodes,
                  "config_seeds": config_cfg.sweep.seeds,
                  "config_episodes": config_cfg.sweep.episodes},
        "meta": {k: meta.get(k) for k in ("setup_seconds", "compile_seconds", "run_seconds",
                                          "env_steps_per_second", "git_commit")},
        "run": run_info, "rows": rows(args.out)}


def command(args) -> str:
    """The command that makes this study again (``--out``, ``--report``, ``--reuse`` left
    out: they say where, not what)."""
    parts = [SCRIPT, "--config", args.config, "--rules", args.rules]
    parts += [f"--prior-option {k}={v:g}" for k, v in args.prior_option]
    parts += [f"--{name} {getattr(args, name)}" for name in ("seed", "seeds", "episodes")
              if getattr(args, name) is not None and (name != "seed" or args.seed != SEED)]
    return " ".join(parts + (["--quick"] if args.quick else []))


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--config", default=CONFIG)
    p.add_argument("--rules", default=RULES)
    p.add_argument("--prior-option", type=parse_option, action="append", default=[],
                   metavar="KEY=NUMBER", help="a prior option (prior.KEY), e.g. model_error=0")
    p.add_argument("--seed", type=int, default=SEED)
    p.add_argument("--seeds", type=int, help="fewer seeds than the config's (the report says)")
    p.add_argument("--episodes", type=int, help="fewer episodes (the report says)")
    p.add_argument("--out", type=Path, help="the sweep's folder (runs/lambda_rules_<study>)")
    p.add_argument("--report", type=Path, default=Path("benchmarks/reports"))
    p.add_argument("--reuse", action="store_true")
    p.add_argument("--render", action="store_true", help="only rebuild the report from the"
                   f" stored studies ({STORE})")
    p.add_argument("--quick", action="store_true", help="the tests' tiny sizes: seconds, to"
                   " check the script, not the study")
    args = p.parse_args(argv)
    store_path = args.report / STORE
    if not args.render:
        key = study_key(args.config, args.prior_option) + ("_quick" if args.quick else "")
        args.out = args.out or Path(f"runs/lambda_rules_{key}")
        study = next((s for s in STUDIES if s.key == key), None)
        args.title = (study.title if study else key) + (" (--quick)" if args.quick else "")
        args.command = command(args)
        config_cfg = config_lib.load(args.config)
        cfg = common.smoke_sized(config_cfg) if args.quick else config_cfg
        rules = tuple(x for x in args.rules.split(",") if x)
        sweep = dataclasses.replace(cfg.sweep, rules=rules, seed=args.seed,
                                    seeds=args.seeds or cfg.sweep.seeds,
                                    episodes=args.episodes or cfg.sweep.episodes)
        prior = dataclasses.replace(cfg.prior, options={**cfg.prior.options,
                                                        **dict(args.prior_option)})
        cfg = config_lib.validate(dataclasses.replace(cfg, sweep=sweep, prior=prior))
        if args.quick:
            config_cfg = cfg
        run_info = run_or_reuse(cfg, args.out, args.reuse)
        store = load_store(store_path)  # read after the run: another study may have landed
        store["studies"][key] = entry_for(args, cfg, config_cfg, rules, run_info,
                                          store["studies"].get(key))
        args.report.mkdir(parents=True, exist_ok=True)
        store_path.write_text(json.dumps(store, indent=1, sort_keys=True) + "\n")
    path = args.report / "lambda_rules.md"
    write_report(path, render(load_store(store_path)))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
