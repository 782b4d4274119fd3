"""Render the README's results and performance tables from the reports, so they cannot drift.

    python docs/make_tables.py           # rewrite the tables in README.md and docs/performance.md
    python docs/make_tables.py --check   # exit 1, naming the file, when a table is out of date

The results table reads each study's per-variant table in ``benchmarks/reports/*.md``
(``STUDIES`` names the report, the section and the columns); the performance table reads
``benchmarks/results/bench.json``: for each key of ``HEADLINE`` its median ``K``, its
range ``K_spread`` ([min, max]) and the top-level ``command`` (and ``section_runs``: the
sections measured again by ``run.py --only``), falling back to the older
file's ``sections.<section>.K`` and ``mode`` where those are missing, and leaving out a
key that is absent. Each table sits between ``<!-- NAME -->`` and ``<!-- /NAME -->``;
everything outside the markers is left alone. Only the standard library is used.
"""

from __future__ import annotations

import argparse
import itertools
import json
import re
import sys
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
REPORTS = ROOT / "benchmarks" / "reports"
BENCH = ROOT / "benchmarks" / "results" / "bench.json"
TARGETS = (ROOT / "README.md", ROOT / "docs" / "performance.md")
FINAL = "final improvement (mean ± std over seeds)"
STD = "all-episode std"


@dataclass(frozen=True)
class Study:
    """One row: a report's per-variant table (the first one with ``final`` after ``after``)."""

    label: str
    report: str
    after: str = ""               # a line of the report the table follows ("" = anywhere)
    final: str = FINAL            # the column of the final improvement ("a ± s" or "a [l, h]")
    std: str | None = STD         # the column of the all-episode std (None: not shown)
    where: tuple[str, str] | None = None  # (column, value): keep only these rows
    command: str | None = None    # default: the report's "Produced by `...`" command
    unit: str = ""
    rules: str = ""               # the study's section title in lambda_rules.md ("" = none)


CAR_FOLLOWING_OFF_POLICY = ("td3", "sac")  # their reports: car_following_<algo>.md
STUDIES = (
    Study("cartpole, DDPG, 400 episodes", "cartpole_ddpg.md",
          rules="cartpole DDPG, 400 episodes"),
    Study("cartpole, DDPG, 1500 episodes (the paper's budget), default loop",
          "ddpg_loop_options.md", final="paper_budget: final (± std over seeds)",
          std="paper_budget: all-episode std", rules="cartpole DDPG, 1500 episodes"),
    Study("cartpole, DDPG, 1500 episodes, the original's loop", "ddpg_loop_options.md",
          final="reference: final (± std over seeds)", std="reference: all-episode std"),
    *(Study(f"cartpole, DDPG, 400 episodes, prior's model error {float(err):g}{note}",
            "prior_quality.md", after="## Every cell",
            final="final improvement, mean [95% CI]", std="all-episode std [95% CI]",
            where=("prior.model_error", err),
            rules=f"cartpole DDPG, 400 episodes, prior's model error {float(err):g}" * tried)
      for err, note, tried in (("0", "", True), ("1.50", " (prior alone unstable)", False),
                               ("2.50", " (prior alone unstable)", True))),
    *(Study(f"cartpole, {algo.upper()}, 400 episodes", "td3_sac_cartpole.md",
            after=f"{algo.upper()}:", final="final improvement (mean ± seed std)",
            command=f"python -m corerl_jax.sweep configs/cartpole_{algo}_cpu.yaml"
                    f" --out runs/{algo}")
      for algo in ("td3", "sac")),
    Study("cartpole, PPO, 3000 episodes", "cartpole_ppo_trpo.md", after="## PPO",
          rules="cartpole PPO"),
    Study("cartpole, TRPO, 3000 episodes", "cartpole_ppo_trpo.md", after="## TRPO",
          rules="cartpole TRPO"),
    Study("car-following, DDPG, generated traffic", "car_following.md",
          after="## Generated data (simulated human platoon)",
          rules="car-following DDPG, generated traffic"),
    Study("car-following, DDPG, real OpenACC traffic", "car_following.md",
          after="## OpenACC ZalaZone data (real human drivers)",
          rules="car-following DDPG, real traffic (OpenACC)"),
    Study("car-following, PPO, generated traffic, 1000 episodes", "car_following_ppo.md",
          after="## Generated data (simulated human platoon)"),
    Study("car-following, PPO, real OpenACC traffic, 1000 episodes", "car_following_ppo.md",
          after="## OpenACC ZalaZone data (real human drivers)"),
    Study("car-following, TRPO, generated traffic, 1000 episodes", "car_following_trpo.md",
          after="## Generated data (simulated human platoon)"),
    Study("car-following, TRPO, real OpenACC traffic, 1000 episodes", "car_following_trpo.md",
          after="## OpenACC ZalaZone data (real human drivers)"),
    *(Study(f"car-following, {algo.upper()}, {where}", f"car_following_{algo}.md", after=after)
      for algo in CAR_FOLLOWING_OFF_POLICY
      for where, after in (("generated traffic", "## Generated data (simulated human platoon)"),
                           ("real OpenACC traffic",
                            "## OpenACC ZalaZone data (real human drivers)"))),
    Study("racecar (short track), DDPG, 3 seeds, 50 episodes: lap time gained on the prior",
          "racecar.md", after="## Lap times", final="final lap gain (s, mean ± std over seeds)",
          std=None, command="python benchmarks/studies/reproduce_racecar.py", unit=" s",
          rules="the racecar (DDPG)"),
    Study("brax inverted_pendulum, DDPG, `lqr_from_sim` prior, 150 episodes", "brax_tasks.md",
          after="### inverted_pendulum",
          command="python -m corerl_jax.sweep configs/inverted_pendulum_ddpg_cpu.yaml"),
    Study("brax inverted_double_pendulum, DDPG, `lqr_from_sim` prior, 100 episodes",
          "brax_tasks.md", after="### inverted_double_pendulum",
          command="python -m corerl_jax.sweep configs/inverted_double_pendulum_ddpg_cpu.yaml"),
    Study("Playground cartpole balance (MJX), DDPG, `lqr_from_sim` prior, 200 episodes",
          "playground_tasks.md", after="### playground_cartpole_balance",
          command="python -m corerl_jax.sweep configs/playground_cartpole_balance_ddpg_cpu.yaml"),
)

# bench.json's headline ratios: (key, the section of the older file, what it compares)
HEADLINE = (  # (key, section, what, what differs between the two sides)
    ("speedup_vs_sequential", "sweep", "DDPG grid vs the same learner one run at a time per"
     " core", "steps/s of 4 runs, one per core at once"),
    ("speedup_vs_python_loop", "sweep", "DDPG grid vs a per-step Python loop (the original's),"
     " one per core", "one process per core"),
    ("speedup_vs_sb3", "sweep", "DDPG grid vs Stable-Baselines3 DDPG (torch CPU), one run per"
     " core", "one process per core; SB3's critic takes the action at layer 1"),
    ("speedup_vs_rejax_td3", "same", "TD3 grid vs rejax TD3, as many seeds vmapped on the"
     " same devices", "the same TD3 (2 critics taking the action at the input, target"
     " smoothing, the actor every 2nd env step: ours `critic_action_layer: 1`, `delay_clock:"
     " steps`); buffer 1e4 (ours 1e5)"),
    ("speedup_vs_rejax_td3_updates", "same", "TD3 grid, the delay on each run's updates, vs"
     " rejax TD3", "as the row above, but ours `delay_clock: updates` (the default): the"
     " actor every 2nd update of each run, computed at every update under vmap"),
    ("speedup_vs_rejax_sac", "same", "SAC grid vs rejax SAC, as many seeds vmapped on the"
     " same devices", "the same SAC (2 critics taking the action at the input, learned"
     " temperature; ours `critic_action_layer: 1`); buffer 1e4 (ours 1e5)"),
    ("speedup_vs_sbx_td3", "same", "TD3 grid vs SBX TD3 (JAX), one run per core",
     "one process per core; ours as in the rejax row"),
    ("speedup_ddpg_vs_rejax_td3", "sweep", "DDPG grid vs rejax TD3, as many seeds vmapped on"
     " the same devices", "not the same algorithm: ours 1 critic, no target smoothing; rejax 2"
     " critics, policy delay 1; buffer 1e4 (ours 1e5)"),
    ("fraction_of_limit", "sweep", "DDPG grid vs its ceiling, the bare vmapped update",
     "full buffers on both sides"),
    ("speedup_vs_sequential_ppo", "sweep", "PPO grid vs the same learner one run at a time per"
     " core", "4 runs, one per core at once"),
    ("speedup_vs_rejax_ppo", "sweep", "PPO grid vs rejax PPO, as many seeds vmapped on the"
     " same devices",
     "96 (ours 100) steps per env per update, 30 (31) minibatches"),
    ("env_speedup_vs_gymnax_b1024", "env", "cartpole env, batch 1024, vs gymnax CartPole-v1",
     "both on one device"),
    ("env_speedup_vs_gymnax_b1", "env", "cartpole env, batch 1, vs gymnax CartPole-v1",
     "ours at one of two speeds under XLA:CPU's concurrency scheduler (docs/performance.md)"),
    ("env_speedup_vs_numpy", "env", "cartpole env, batch 1024 per core, vs a NumPy single-env"
     " loop per core", "both on every core at once"),
    ("flop_utilization", "flops", "DDPG update (64-64) FLOP/s over the matmul peak", ""),
    ("flop_utilization_paper", "flops", "DDPG update (400-300) FLOP/s over the matmul peak",
     ""),
    ("warm_speedup", "compile", "compile seconds of the five CPU configs, cold over warm"
     " caches", "two rounds in --quick, set-up and compile only; the worst config in"
     " docs/performance.md"),
)


# ------------------------------------------------------------------------------ parsing
def num(text: str) -> float | None:
    """A report's number ("-1.10e+05", "4.11e-04", "0"); None for "–" or an empty cell."""
    text = text.strip().replace("−", "-").replace(" ", "")
    try:
        return float(text)
    except ValueError:
        return None


def cell(text: str) -> tuple[float | None, str]:
    """("a ± s" or "a [l, h]", bold or not) -> (a, the spread as printed after a)."""
    text = text.replace("**", "")  # a hand-written report marks its best variant in bold
    m = re.match(r"\s*([^\s±\[]+)\s*(±\s*\S+|\[[^\]]*\])?", text)
    if not m:
        return None, ""
    spread = m.group(2) or ""
    if spread.startswith("±"):
        s = num(spread[1:])
        spread = f"± {fmt(s, digits=2)}" if s is not None else ""
    elif spread:
        lo, hi = (num(v) for v in spread[1:-1].split(","))
        spread = f"[{fmt(lo, digits=2)}, {fmt(hi, digits=2)}]"
    return num(m.group(1)), spread


def split_row(line: str) -> list[str]:
    """The cells of a markdown table row (an escaped ``\\|`` stays inside its cell)."""
    return [c.strip().replace("\\|", "|") for c in re.split(r"(?<!\\)\|", line.strip())[1:-1]]


def find_table(text: str, after: str, column: str) -> list[dict[str, str]]:
    """The first markdown table after the line ``after`` whose header has ``column``."""
    lines = text.splitlines()
    start = 0
    if after:
        hits = [i for i, line in enumerate(lines) if line.strip() == after]
        if not hits:
            raise ValueError(f"no line {after!r}")
        start = hits[0]
    for i in range(start, len(lines) - 1):
        if lines[i].startswith("|") and column in split_row(lines[i]):
            header = split_row(lines[i])
            rows = []
            for line in lines[i + 2:]:
                if not line.startswith("|"):
                    break
                rows.append(dict(zip(header, split_row(line), strict=False)))
            return rows
    raise ValueError(f"no table with the column {column!r} after {after!r}")


def fixed_lam(variant: str) -> float | None:
    """``lam=4`` / ``λ=4`` -> 4.0; None for ``adaptive``."""
    m = re.fullmatch(r"(?:lam|λ)\s*=\s*(\S+)", variant.strip())
    return num(m.group(1)) if m else None


def report_command(text: str) -> str | None:
    m = re.search(r"(?:Produced|Generated) by `([^`]+)`", text)
    return m.group(1) if m else None


# ---------------------------------------------------------------------------- rendering
def fmt(x: float | None, sign: bool = False, digits: int = 3) -> str:
    """Integers from 10 up (spaces between thousands), ``digits`` significant ones below."""
    if x is None:
        return "–"
    if x == 0:
        return "0"
    text = f"{x:,.0f}".replace(",", " ") if abs(x) >= 10 else f"{x:.{digits}g}"
    return f"+{text}" if sign and x > 0 else text


def study_row(study: Study, reports: Path) -> list[str]:
    """[study, best fixed λ, adaptive (rank), std λ=0 → largest, command and report]."""
    text = (reports / study.report).read_text()
    rows = find_table(text, study.after, study.final)
    if study.where:
        rows = [r for r in rows if r.get(study.where[0]) == study.where[1]]
    if not rows:
        raise ValueError(f"{study.report}: no rows for {study.label!r}")
    final = {r["variant"]: cell(r[study.final]) for r in rows}
    fixed = sorted((lam, v) for v in final if (lam := fixed_lam(v)) is not None)
    scored = [v for v in final if final[v][0] is not None]
    best = max((final[v][0] for _, v in fixed if final[v][0] is not None), default=None)
    tied = [v for _, v in fixed if best is not None and final[v][0] == best]
    best_text = ("λ = " + ", ".join(fmt(fixed_lam(v)) for v in tied) + ": "
                 + " ".join(filter(None, (fmt(best, sign=True), final[tied[0]][1])))
                 + study.unit) if tied else "–"
    # every adaptive variant with a score (named when there are several)
    adaptive_names = [v for v in final if fixed_lam(v) is None and final[v][0] is not None]
    parts = []
    for name in adaptive_names:
        a, spread = final[name]
        rank = 1 + sum(final[v][0] > a for v in scored)  # a variant without a score: below
        parts.append(("" if len(adaptive_names) == 1 else f"{name}: ")
                     + " ".join(filter(None, (fmt(a, sign=True), spread))) + study.unit
                     + f" ({rank} of {len(final)})")
    adaptive = "; ".join(parts) or "–"
    std_text = "–"
    if study.std:
        stds = [cell(next(r for r in rows if r["variant"] == v)[study.std])[0] for _, v in fixed]
        if stds and None not in stds:
            steady = all(b < a for a, b in itertools.pairwise(stds))
            std_text = f"{fmt(stds[0])} → {fmt(stds[-1])}" + (", monotone" if steady else "")
    command = study.command or report_command(text)
    if not command or command not in text:
        raise ValueError(f"{study.report}: the command {command!r} is not in the report")
    link = f"[{study.report}](benchmarks/reports/{study.report})"
    return [study.label, best_text, adaptive, std_text, f"`{command}` ({link})"]


RULES_REPORT = "lambda_rules.md"
RULES_FINAL = "final improvement [95 % interval]"
NOT_RUN = "## Studies not yet run"


def rule_name(variant: str) -> str | None:
    """``adaptive`` -> ``paper``, ``adaptive_scaled`` -> ``scaled``; None for a fixed λ."""
    if variant == "adaptive":
        return "paper"
    return variant.removeprefix("adaptive_") if variant.startswith("adaptive_") else None


def rules_cell(study: Study, reports: Path) -> str:
    """Each λ rule's rank in the study's section of lambda_rules.md, the best fixed λ's in
    brackets: "scaled 1, paper 4 of 9 (λ = 4: 2)"; "not run yet" where the report lists
    the study as not run, "–" for a row without a rules study."""
    if not study.rules:
        return "–"
    text = (reports / RULES_REPORT).read_text()
    head = f"## {study.rules}"
    if head not in text.splitlines():
        not_run = text.split(NOT_RUN, 1)[1] if NOT_RUN in text else ""
        if f"- {study.rules}: " in not_run:
            return "not run yet"
        raise ValueError(f"{RULES_REPORT}: no section {head!r} and not listed as not run")
    rows = find_table(text, head, RULES_FINAL)
    rank = {r["variant"]: int(r["rank"].split()[0]) for r in rows}
    rules = sorted((rank[v], name) for v in rank if (name := rule_name(v)))
    fixed = [(rank[v], fixed_lam(v)) for v in rank if fixed_lam(v) is not None]
    best = min(fixed) if fixed else None
    text = ", ".join(f"{name} {k}" for k, name in rules) + f" of {len(rows)}"
    if best:
        text += f" (λ = {fmt(best[1])}: {best[0]})"
    return f"{text} ([{RULES_REPORT}](benchmarks/reports/{RULES_REPORT}))"


def md_table(header: list[str], rows: list[list[str]], align: str) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join(align) + "|"]
    return "\n".join(lines + ["| " + " | ".join(r) + " |" for r in rows])


def results_table(reports: Path = REPORTS) -> str:
    rows = [study_row(s, reports) for s in STUDIES]
    rows = [[*r[:3], rules_cell(s, reports), *r[3:]] for s, r in zip(STUDIES, rows, strict=True)]
    header = ["study", "best fixed λ: final", "adaptive λ: final (rank)",
              "λ rules, fresh seeds: rank (best fixed λ)",
              "all-episode std, λ = 0 → largest λ", "command (report)"]
    return md_table(header, rows, ["---", "---", "---", "---", "---", "---"])


def ratio_text(key: str, x: float) -> str:
    return f"{100 * x:.1f} %" if key.startswith(("flop", "fraction")) else f"{x:,.1f}×"


def bench_rows(bench: dict) -> list[list[str]]:
    """One row per headline key found in ``bench``: what, median, range, rounds."""
    rows = []
    for key, section, what, differs in HEADLINE:
        value = bench.get(key, bench.get("sections", {}).get(section, {}).get(key))
        if not isinstance(value, int | float):
            continue
        spread = bench.get(f"{key}_spread")
        shown = (f"{ratio_text(key, spread[0])} – {ratio_text(key, spread[1])}"
                 if isinstance(spread, list | tuple) and len(spread) == 2 else "–")
        rounds = bench.get(f"{key}_rounds")
        rows.append([what, ratio_text(key, value), shown,
                     str(len(rounds)) if isinstance(rounds, list) else "–", differs or "–",
                     f"`{key}`"])
    return rows


def bench_command(bench: dict) -> str:
    if bench.get("command"):
        return bench["command"]
    mode = bench.get("mode", "full")
    return "python benchmarks/speed/run.py" + ("" if mode == "full" else f" --{mode}")


def bench_machine(bench: dict, when: bool) -> str:
    """'2-core Intel Xeon, jax 0.9.2' (with ``when``: its date and load too)."""
    m = bench.get("machine_info") or bench.get("machine", {})
    if isinstance(m, str):  # a description only
        return m
    parts = [f"{m.get('cores', '?')}-core {m.get('cpu', 'CPU')}"]
    if m.get("versions", {}).get("jax"):
        parts.append(f"jax {m['versions']['jax']}")
    if when and m.get("date"):
        parts.append(str(m["date"]))
    if when and m.get("load_average_1min") is not None:
        parts.append(f"1-minute load {m['load_average_1min']:.1f} at the start")
    return ", ".join(parts)


def perf_table(bench: dict, when: bool = False) -> str:
    rows = bench_rows(bench)
    table = md_table(["comparison (ours / theirs)", "median", "min – max", "rounds",
                      "what differs", "key"], rows, ["---", "---:", "---:", "---:", "---", "---"])
    paired = isinstance(bench.get("speedup_vs_sequential_rounds"), list)
    how = ("each ratio the median of its rounds, with their range: in every round, after a"
           " warm-up round, ours and the peer are timed back to back, each the best of two to"
           " five calls, the order flipped every other round; a peer that runs one run per"
           " process runs one per core at once" if paired
           else "ratios measured side by side in one run")
    again = "".join(section_run_text(name, r, when)
                    for name, r in bench.get("section_runs", {}).items())
    more = "" if when else (" All numbers, and how far runs agree:"
                            " [docs/performance.md](docs/performance.md).")
    return (f"Measured by `{bench_command(bench)}` on a {bench_machine(bench, when)}"
            f" (`benchmarks/results/bench.json`; {how}).{again}{more}\n\n" + table)


def section_run_text(name: str, run: dict, when: bool) -> str:
    """' The rows of keys ... were measured again by `...`' (with ``when``: its date and
    load, which can be far from the whole run's; the README points to them)."""
    keys = ", ".join(f"`{k}`" for k, section, *_ in HEADLINE if section == name)
    if not when:
        return (f" The rows of {keys} were measured again by `{run['command']}` (its machine"
                " and load: docs/performance.md).")
    load = f", {str(run.get('machine', '')).split(';')[0]}"
    if run.get("load_average_start") and run.get("load_average_end"):
        load += (f", 1-minute load {run['load_average_start'][0]:.1f} at its start and"
                 f" {run['load_average_end'][0]:.1f} at its end")
    return f" The rows of {keys} were measured again by `{run['command']}`{load}."


# ------------------------------------------------------------------------------ writing
def replace_block(text: str, name: str, body: str) -> str:
    """``text`` with the lines between ``<!-- name -->`` and ``<!-- /name -->`` set to body."""
    pattern = re.compile(rf"(<!-- {name}\b[^>]*-->\n)(.*?)(<!-- /{name} -->)", re.S)
    if not pattern.search(text):
        return text
    return pattern.sub(lambda m: m.group(1) + body.rstrip("\n") + "\n" + m.group(3), text)


def read_block(text: str, name: str) -> str | None:
    """The lines between ``<!-- name ... -->`` and ``<!-- /name -->`` (the docs site's hook
    includes the README's tables with it), or None."""
    m = re.search(rf"<!-- {name}\b[^>]*-->\n(.*?)<!-- /{name} -->", text, re.S)
    return m.group(1) if m else None


def render(text: str, blocks: dict[str, str]) -> str:
    for name, body in blocks.items():
        text = replace_block(text, name, body)
    return text


def blocks_for(path: Path, bench: dict, reports: Path) -> dict[str, str]:
    detailed = path.name != "README.md"  # docs/performance.md also names the date and load
    return {"results-table": results_table(reports),
            "performance-table": perf_table(bench, when=detailed)}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--check", action="store_true",
                   help="change nothing; exit 1 when a table differs from the reports")
    args = p.parse_args(argv)
    bench = json.loads(BENCH.read_text()) if BENCH.exists() else {}
    stale = []
    for path in TARGETS:
        old = path.read_text()
        new = render(old, blocks_for(path, bench, REPORTS))
        if new == old:
            continue
        if args.check:
            stale.append(path.relative_to(ROOT))
        else:
            path.write_text(new)
            print(f"wrote {path.relative_to(ROOT)}")
    if stale:
        print("out of date with the reports: " + ", ".join(map(str, stale))
              + " (run python docs/make_tables.py)", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
