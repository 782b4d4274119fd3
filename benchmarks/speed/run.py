"""All benchmarks in one process: ``DIR/bench.json`` and ``DIR/bench.md``.

    python benchmarks/speed/run.py [--quick | --smoke] [--peer-python PATH] [--out DIR]

Runs (1) env throughput, (2) sweep throughput vs peers, (2e) TD3 and SAC against the same
algorithms in rejax and SBX, (3) FLOP utilisation, (4) memory, (5) compile seconds per
config, cold and warm, (6) where a DDPG step's time goes (see each module's docstring),
writes each
section's ``<name>.json`` / ``<name>.md`` and
the summary ``bench.json`` and ``bench.md`` (tables). ``bench.json`` holds ``command``
and ``machine`` (strings), ``machine_info``, the load averages at the start and the end,
every section, and for every headline key ``K`` (``speedup_*``, ``env_speedup_*``,
``fraction_of_limit``, ``flop_utilization*``, ...): ``K`` (the median), ``K_rounds`` (the
per-round values) and ``K_spread`` (``[min, max]``). Ratios are ours over theirs, the two
alternated in rounds in this run (a shared machine's speed drifts by 2x within an hour);
absolute numbers depend on the load. Full: about 20 minutes on 2 cores; --quick:
under 15; --smoke: a minute (what CI runs: it checks the code, not the speed).
"""

from __future__ import annotations

import sys
from pathlib import Path

if __name__ == "__main__":  # run as a file: import `benchmarks` from the repo root
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from corerl_jax.runtime.hostdevices import configure_host_devices

configure_host_devices([])  # one XLA device per core, before jax is imported

import argparse  # noqa: E402
import json  # noqa: E402
import os  # noqa: E402
import time  # noqa: E402

from benchmarks import common  # noqa: E402
from benchmarks.speed import (  # noqa: E402
    benchlib,
    compile_times,
    env_throughput,
    flops,
    memory,
    same_algorithm,
    step_profile,
    sweep_throughput,
)

TITLES = {"env": ("env_throughput", "Environment throughput"),
          "sweep": ("sweep_throughput", "Sweep throughput"),
          "same": ("same_algorithm", "TD3 and SAC against rejax and SBX, the same algorithm"),
          "flops": ("flops", "How close to the matmul peak"),
          "memory": ("memory", "Memory per run"),
          "compile": ("compile_times", "Compile seconds per CPU config, cold and warm"),
          "profile": ("step_profile", "Where a DDPG step's time goes")}


def summary_table(bench: dict) -> str:
    rows = []
    for key, _, what in benchlib.HEADLINE_KEYS:
        spread = bench.get(f"{key}_spread")
        n = len(bench.get(f"{key}_rounds") or [])
        rows.append([f"`{key}`", what, benchlib.shown(key, bench.get(key)),
                     "–" if not spread else
                     f"{benchlib.shown(key, spread[0])} –"
                     f" {benchlib.shown(key, spread[1])}",
                     str(n)])
    return benchlib.md_table(["key", "what (ours / theirs)", "median of the rounds",
                              "min – max", "rounds"], rows)


def write_summary(bench: dict, out: Path, elapsed: float) -> str:
    """``out/bench.json`` and ``out/bench.md`` from the sections measured so far (written
    after every section, so that a run cut short keeps what it measured: ``complete``
    says whether every section ran); returns the markdown."""
    if not bench.get("section_runs"):  # (else the whole run's, and each re-run's own)
        bench["seconds"]["total"] = elapsed
        bench["load_average_end"] = list(os.getloadavg())
    bench["complete"] = all(name in bench["sections"] for name in TITLES)
    for key, section, _ in benchlib.HEADLINE_KEYS:  # K, K_rounds and K_spread of each
        for k in (key, f"{key}_rounds", f"{key}_spread"):
            bench[k] = bench["sections"].get(section, {}).get(k)
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench.json").write_text(json.dumps(bench, indent=2, default=float) + "\n")
    load = " / ".join(f"{x:.1f}" for x in bench["load_average_start"])
    load_end = " / ".join(f"{x:.1f}" for x in bench["load_average_end"])
    parts = [f"# Benchmarks (`{bench['command']}`)",
             f"Machine: {bench['machine']}. Load average (1 / 5 / 15 min) {load} at the start,"
             f" {load_end} at the end. Total {bench['seconds']['total'] / 60:.1f} min"
             + ("." if bench["complete"] else "; INCOMPLETE: the sections below that say"
                " 'not run' did not finish."),
             "## Summary",
             "Each ratio: ours and the peer alternated in rounds after a warm-up round, the"
             " median of the per-round ratios and their min – max (see each section).",
             summary_table(bench)]
    for name, r in bench.get("section_runs", {}).items():
        parts.insert(2, f"Section `{name}` re-measured by `{r['command']}`: {r['machine']};"
                     f" load average (1 min) {r['load_average_start'][0]:.1f} at its start,"
                     f" {r['load_average_end'][0]:.1f} at its end.")
    for name, (_, title) in TITLES.items():
        parts += [f"## {title}", bench["sections"].get(name, {}).get("table", "not run")]
    text = "\n\n".join(parts) + "\n"
    (out / "bench.md").write_text(text)
    return text


def keep_others(old_path: Path, bench: dict, only: list[str]) -> dict:
    """``--only``: the whole run in ``old_path`` with ``only``'s sections to be measured
    again; each re-measured section's command, machine and load go to ``section_runs``.
    A kept sweep section's ratio keys are taken again from its stored rounds (a key
    renamed since it ran keeps its row)."""
    if not old_path.is_file():
        raise SystemExit(f"--only: no {old_path} to keep the other sections from; run the"
                         " whole suite first")
    old = json.loads(old_path.read_text())
    if old.get("mode") != bench["mode"]:
        raise SystemExit(f"--only: {old_path} was measured in mode {old.get('mode')!r}, this"
                         f" run is {bench['mode']!r}; use the same mode")
    for name in only:
        old["sections"].pop(name, None)
        old["seconds"].pop(name, None)
        old.setdefault("section_runs", {})[name] = {
            "command": bench["command"] + f" --only {','.join(only)}",
            "machine": bench["machine"], "load_average_start": bench["load_average_start"]}
    if "sweep" in old["sections"]:
        sweep_throughput.put_ratios(old["sections"]["sweep"])
    for key, section, _ in benchlib.HEADLINE_KEYS:  # a key that moved to another section
        for name, res in old["sections"].items():
            for k in (key, f"{key}_rounds", f"{key}_spread") if name != section else ():
                res.pop(k, None)
    return old


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    benchlib.add_mode_flags(p)
    p.add_argument("--out", type=Path, default=common.RESULTS)
    p.add_argument("--only", metavar="NAME[,NAME]", help="measure only these sections"
                   f" ({', '.join(TITLES)}) and keep the others from OUT/bench.json")
    args = p.parse_args(argv)
    benchlib.use_flags(args)
    only = args.only.split(",") if args.only else list(TITLES)
    if set(only) - set(TITLES):
        raise SystemExit(f"--only: no section {sorted(set(only) - set(TITLES))}; the sections"
                         f" are {', '.join(TITLES)}")
    machine = benchlib.machine_info()
    flag = "" if args.mode == "full" else f" --{args.mode}"
    bench: dict = {"command": f"python benchmarks/speed/run.py{flag}",
                   "machine": benchlib.machine_line(machine), "machine_info": machine,
                   "mode": args.mode, "load_average_start": list(os.getloadavg()),
                   "seconds": {}, "sections": {}}
    if args.only:
        bench = keep_others(args.out / "bench.json", bench, only)
    t_all = time.perf_counter()
    steps = [("env", lambda: env_throughput.run(args.mode)),
             ("sweep", lambda: sweep_throughput.run(args.mode)),
             ("same", lambda: same_algorithm.run(args.mode)),
             ("flops", lambda: flops.run(args.mode, bench["sections"].get("sweep"))),
             ("memory", lambda: memory.run(args.mode)),
             ("compile", lambda: compile_times.run(args.mode)),
             ("profile", lambda: step_profile.run(args.mode))]
    for name, fn in (step for step in steps if step[0] in only):
        t0 = time.perf_counter()
        print(f"== {name}", flush=True)
        bench["sections"][name] = fn()
        bench["seconds"][name] = time.perf_counter() - t0
        if name in bench.get("section_runs", {}):
            bench["section_runs"][name]["load_average_end"] = list(os.getloadavg())
        file, title = TITLES[name]
        benchlib.write(args.out, file, {"machine": machine, "mode": args.mode,
                                        **bench["sections"][name]}, title)
        text = write_summary(bench, args.out, time.perf_counter() - t_all)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
