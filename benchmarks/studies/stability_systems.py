"""The robust certificate of five systems from their sweep configs, against the adversary:
writes benchmarks/reports/stability_systems.md (and one JSON per system in
benchmarks/results/stability_systems/).

    python benchmarks/studies/stability_systems.py [--only NAME ...] [--warm] [--report-only]
    python benchmarks/studies/stability_systems.py --only extending_pendulum --lams 4 --out DIR

Each system is one run of ``python -m corerl_jax.stability --config CONFIG --lams 2,4,16
--json`` (the robust method, the only one for a config) in its own process with an empty
compile cache (a user's first run), timed (wall clock and CPU seconds of the process)
with the machine's load average before and after, since the machine may be shared.
``--warm`` times a second run with the programs cached. ``--report-only`` rewrites the
report from the stored JSON files. ``--out DIR`` keeps the JSON files in
``DIR/stability_systems/`` and the report in ``DIR/stability_systems.md`` instead;
``--lams`` certifies other λ values.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

if __name__ == "__main__":  # run as a file: import `benchmarks` from the repo root
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from benchmarks.common import REPORTS, RESULTS, ROOT

OUT = RESULTS / "stability_systems"
REPORT = REPORTS / "stability_systems.md"
LAMS = "2,4,16"
SYSTEMS = (  # name, config, what
    ("cartpole", "configs/cartpole_ddpg_cpu.yaml", "the paper's cartpole, H-infinity prior"),
    ("brax_inverted_pendulum", "configs/inverted_pendulum_ddpg_cpu.yaml",
     "brax inverted pendulum, lqr_from_sim (model error 0.3)"),
    ("playground_cartpole_balance", "configs/playground_cartpole_balance_ddpg_cpu.yaml",
     "MuJoCo Playground cartpole balance, lqr_from_sim (model error 0.6)"),
    ("extending_pendulum", "tests/configs/byo_pendulum_lqr.yaml",
     "docs/extending.md's pendulum, lqr_from_sim (model error 0.3)"),
    ("cartpole_narrow_prior", "tests/configs/cartpole_narrow_prior.yaml",
     "a prior that saturates below the motor: the H-infinity gain clipped at ±2 N on a"
     " ±5 N cartpole (model error 0.6)"),
)


NOTES = {
    "cartpole": "The general method on the cartpole: about twice the |theta| bound of the"
                " dedicated `--env cartpole` certificate (0.052 and 0.0135 rad at lambda = 4"
                " and 16, exact quasi-LPV structure and 32 cells; its JSON is unchanged), and"
                " |x| bounds beyond the task's 2.4 m termination: the set is invariant for"
                " the simulator's dynamics, the episode would end first.",
    "playground_cartpole_balance": "Not re-run with this version (MuJoCo Playground is an"
                " optional package, not installed where it ran): the stored run of the"
                " previous version. Its lqr_from_sim prior saturates at the env's action"
                " bounds, so the learner's authority, and the certificate, are the same in"
                " both versions, as the re-runs of the other lqr_from_sim and hinf systems here"
                " show.",
    "cartpole_narrow_prior": "The learner acts within the env's ±5 N, as the sweep's"
                " learners do, and the prior saturates at its own ±2 N. At λ = 2 the"
                " learner's share 5/3 N outweighs the prior's largest 2/3 · 2 N: a constant"
                " push drops the pole, and λ = 2 is refused in one line. A certificate that"
                " gave the learner the prior's ±2 N would be smaller, and learners at ±5 N"
                " leave it (tests/test_stability_narrow.py).",
}


def _load() -> str:
    try:
        return Path("/proc/loadavg").read_text().split()[0]
    except OSError:
        return "?"


def run_one(name: str, config: str, cache: str, lams: str = LAMS) -> dict:
    """One CLI run with XLA's compile cache in ``cache`` (a fresh folder: a first run's
    time); its JSON plus the timing, the load and the exit line on a refusal."""
    cmd = [sys.executable, "-m", "corerl_jax.stability", "--config", config, "--lams", lams,
           "--json"]
    load0, t0 = _load(), time.perf_counter()
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_COMPILATION_CACHE")}
    p = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True,
                       env={**env, "PYTHONPATH": str(ROOT), "CORERL_JAX_CACHE_DIR": cache})
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    out = {"name": name, "config": config, "command": "python -m corerl_jax.stability "
           + " ".join(cmd[3:]), "returncode": p.returncode,
           "wall_s": time.perf_counter() - t0,
           "cpu_s": (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime),
           "load_before": load0, "load_after": _load(), "cpus": os.cpu_count(),
           "machine": platform.processor() or platform.machine()}
    if p.returncode == 0:
        out["result"] = json.loads(p.stdout.strip().splitlines()[-1])
    else:
        out["error"] = (p.stderr.strip().splitlines() or ["?"])[-1]
    return out


def _fmt(v) -> str:
    return "–" if v is None else f"{v:.3g}"


def _box(res: dict, who: str) -> str:
    """``[low, high]`` per action of ``who`` (``learner`` or ``prior``)."""
    return " x ".join(f"[{a:g}, {b:g}]" for a, b in zip(res[f"{who}_low"], res[f"{who}_high"],
                                                       strict=True))


def _authority(res: dict) -> str:
    """The learner's and the prior's bounds; a run stored before they were named apart
    recorded the prior's only (``action_low/high``)."""
    if "learner_low" not in res:
        return (f" The prior saturates at {_box(res, 'action')} (a stored run of a version that"
                " recorded no learner bounds).")
    return (f" The learner acts within the env's action bounds {_box(res, 'learner')}, the"
            f" prior saturates at {_box(res, 'prior')}.")


def _parts(r: dict) -> str:
    """Where a run's time went, and the warm rerun's time, as far as recorded."""
    res, out = r.get("result") or {}, ""
    if "seconds_adversary" in res:
        cert = sum(p["seconds"] for p in res["per_lam"])
        out += (f": the env and prior {res['seconds_build']:.0f} s, the certificates"
                f" {cert:.0f} s, the adversary on every λ at once"
                f" {res['seconds_adversary']:.0f} s")
    if "warm_wall_s" in r:
        out += (f"; run again with the compile cache filled: {r['warm_wall_s']:.0f} s wall"
                " clock")
    return out


def report(runs: list[dict]) -> str:
    """The markdown report from the stored runs."""
    lines = ["# The robust certificate of your own system: five systems",
             "", "Generated by `python benchmarks/studies/stability_systems.py` (each row's command"
             " below). Per λ: the certified set's extent |x_i − x*_i| along every state"
             " coordinate (`state_bound`) against the largest deviation an adversarial"
             " learner at full authority reached from the equilibrium (`reach`: bang-bang"
             " sequences optimal for the linearization refined by gradient ascent, and a"
             " greedy bang-bang learner, on the true simulator and the design model), their"
             " ratio (≥ 1: the bound holds; near 1: tight), and the attack from the sets'"
             " boundary (largest support ratio and exact gauge reached, > 1 = broken).",
             "", "The remainder bounds are sampled (every box vertex and uniform points, the"
             " cells' end and middle plants; re-checked on twice as many): that the sampled"
             " maximum is the maximum is the method's assumption (docs/stability.md).", "",
             "The adversary takes 20 gradient steps in each search"
             " (`sim_adversary.ATTACK_ITERS`, `REACH_ITERS`). More did not search better:"
             " on the cartpole and the pendulum at λ = 4 and 16, the attack's support ratios"
             " and gauges were the same to 6 digits at 10, 20 and 40 steps, and the reach was"
             " the same (pendulum) or larger (cartpole: |x1| 0.676 at 30 steps, 0.713 at 15,"
             " against 0.618 at 60) with fewer steps. Every λ is searched in one batch.", ""]
    for r in runs:
        lines += [f"## {r['name']}: {r['what']}", "", f"`{r['command']}`", "",
                  f"Time: {r['wall_s']:.0f} s wall clock, {r['cpu_s']:.0f} CPU seconds"
                  f" ({r['cpus']} cores, load average {r['load_before']} before,"
                  f" {r['load_after']} after), compiling every program (an empty compile"
                  " cache)" + _parts(r) + "."]
        if "result" not in r:
            lines += ["", f"Not run: `{r['error']}`", ""]
            continue
        if r["name"] in NOTES:
            lines += ["", NOTES[r["name"]]]
        res = r["result"]
        names = res["state_names"]
        lines += ["", f"Equilibrium x* = {[round(v, 6) for v in res['equilibrium']['state']]},"
                  f" u* = {res['equilibrium']['action']}; plants from the true simulator to"
                  f" the design model (masses x {1 + res['mass_error']:g}, lengths x"
                  f" {1 + res['length_error']:g}) in {res['n_cells']} cells." + _authority(res),
                  "",
                  "| λ | certified | state_bound (" + ", ".join(names) + ") | reach |"
                  " bound / reach | attack: support ratio, gauge | broken | certificate s |",
                  "|---|---|---|---|---|---|---|---|"]
        for p in res["per_lam"]:
            sb = p["state_bound"]
            att = p["adversary"]
            lines.append(
                f"| {p['lam']:g} | {'yes' if p['certified'] else 'no'} | "
                + ("–" if sb is None else ", ".join(_fmt(v) for v in sb)) + " | "
                + ("–" if p["reach"] is None else ", ".join(_fmt(v) for v in p["reach"]))
                + " | " + ("–" if p["bound_over_reach"] is None else
                           ", ".join(_fmt(v) for v in p["bound_over_reach"])) + " | "
                + ("–" if att is None else
                   f"{att['support_ratio_max']:.6f}, {att['gauge_max']:.6f}")
                + f" | {_fmt(None) if p['broken'] is None else p['broken']}"
                + f" | {p['seconds']:.0f} |")
        why = [f"λ = {p['lam']:g}: {p['reason']}" for p in res["per_lam"] if p["reason"]]
        lines += [""] + [f"- {w}" for w in why] + [""]
    return "\n".join(lines).rstrip() + "\n"


def main(argv=None) -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", nargs="*", default=None, help="system names to (re)run")
    ap.add_argument("--report-only", action="store_true")
    ap.add_argument("--warm", action="store_true", help="time a second run of each system"
                    " with its programs in the compile cache")
    ap.add_argument("--lams", default=LAMS, help=f"the λ values to certify (default {LAMS})")
    ap.add_argument("--out", type=Path, help="the folder of the JSON files and the report"
                    " (default: benchmarks/results/stability_systems and benchmarks/reports)")
    args = ap.parse_args(argv)
    out, report_path = ((args.out / "stability_systems", args.out / "stability_systems.md")
                        if args.out else (OUT, REPORT))
    out.mkdir(parents=True, exist_ok=True)
    runs, missing = [], []
    for name, config, what in SYSTEMS:
        path = out / f"{name}.json"
        if not args.report_only and (args.only is None or name in args.only):
            with tempfile.TemporaryDirectory() as cache:
                r = run_one(name, config, cache, args.lams)
                if args.warm and r["returncode"] == 0:  # again, every program cached
                    r["warm_wall_s"] = run_one(name, config, cache, args.lams)["wall_s"]
            path.write_text(json.dumps(r, indent=1) + "\n")
            print(f"{name}: rc {r['returncode']}, {r['wall_s']:.0f} s", flush=True)
        if path.exists():
            r = json.loads(path.read_text())
            r["what"] = what
            runs.append(r)
        else:
            missing.append((name, config, what))
    text = report(runs)
    for name, _config, what in missing:
        text += (f"\n## {name}: {what}\n\nNot measured: no stored run (`python"
                 f" benchmarks/studies/stability_systems.py --only {name}` measures it).\n")
    report_path.write_text(text)
    print(report_path)


if __name__ == "__main__":
    main()
