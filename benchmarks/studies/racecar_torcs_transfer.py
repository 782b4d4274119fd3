"""Train the racecar in JAX, race the policies on a real TORCS: does a larger λ transfer safer?

    python benchmarks/studies/racecar_torcs_transfer.py [--seed 4747] [--episodes N]
        [--laps 2] [--out runs/racecar_torcs_transfer] [--report benchmarks/reports]
        [--results DIR] [--summary-only] [--smoke]

1. trains ``configs/racecar_ddpg_cpu.yaml`` on ``track: g-track-1`` (TORCS' CG Speedway 1,
   read from ``$TORCS_DATA_DIR``) with fresh seeds (``--seed``), every fixed λ and the
   adaptive one, into ``--out`` (``--results DIR``: an earlier sweep's folder instead);
2. drives every exported policy and the PID prior alone on the JAX ``g-track-1`` from the
   grid, at rest, for the race's time budget: the JAX lap time (the env's ``lap_time``,
   TORCS' first lap from the grid), ``OUT/jax_laps.csv``. The sweep's own evaluation
   reports returns, and its 30 s episodes end before a lap (about 97 s), so the lap is
   timed here the same way on a longer episode of the same env;
3. races them on the server ``$CORERL_TORCS_COMMAND`` (``python -m corerl_jax.torcs.race
   OUT --all --laps N``, under the lock of the real-server tests, one server on UDP 3001),
   and the prior alone the same way: ``OUT/race.csv``;
4. writes ``racecar_torcs_transfer.md``: per λ the JAX lap, the real lap, the gap, the
   share that finished, off-track and damage events. Text below the discussion marker of
   an existing report is kept.

``--summary-only`` skips 1-3 and reports on ``OUT``'s stored jax_laps.csv and race.csv.
``--smoke``: the tests' tiny racecar sweep, raced on the server the environment names (the
fake SCR server in the tests), seconds; its numbers mean nothing.
"""

from __future__ import annotations

import sys
from pathlib import Path

if __name__ == "__main__":  # run as a file: import `benchmarks` from the repo root
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import argparse
import contextlib
import csv
import fcntl
import math
import os
import tempfile
import time

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ROOT / "configs" / "racecar_ddpg_cpu.yaml"
SMOKE_CONFIG = ROOT / "tests" / "configs" / "tiny_racecar.yaml"
REPORT = "racecar_torcs_transfer.md"
JAX_FILE = "jax_laps.csv"
DEFAULT_OUT = "runs/racecar_torcs_transfer"
PRIOR = "prior"  # the PID prior alone, raced beside the policies
LOCK = "torcs-real-server"  # tests/serial.py's lock of the real-server tests (UDP 3001)
JAX_COLUMNS = ("variant", "seed", "jax_lap_s", "jax_laps", "jax_off_track_steps",
               "jax_top_speed_kmh", "jax_end_s")


@contextlib.contextmanager
def server_lock(name: str = LOCK):
    """The flock the real-server tests hold (tests/serial.py): one server on the port."""
    path = os.path.join(tempfile.gettempdir(), f"corerl-jax-{name}.lock")
    with open(path, "w") as f:
        fcntl.flock(f, fcntl.LOCK_EX)  # waits for a test that runs now
        try:
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)


def study_config(smoke: bool, episodes: int | None) -> dict:
    """The CPU config on CG Speedway 1 (the smoke: the tests' tiny racecar on its track)."""
    import yaml

    cfg = yaml.safe_load((SMOKE_CONFIG if smoke else CONFIG).read_text())
    if not smoke:
        cfg["env"]["params"]["track"] = "g-track-1"
    if episodes:
        cfg["sweep"]["episodes"] = episodes
    return cfg


def train(cfg: dict, out: Path, seed: int) -> float:
    """The sweep into ``out``; its wall seconds."""
    import corerl_jax

    t0 = time.perf_counter()
    corerl_jax.run(cfg, out=out, seed=seed, overwrite=True, figures=False, progress=True)
    return time.perf_counter() - t0


class PriorPolicy:
    """The prior alone with the :class:`~corerl_jax.policies.Policy` calls a race makes."""

    stateless = True

    def __init__(self, prior):
        import jax

        self.prior = prior
        self.act = jax.jit(lambda obs: prior(obs))

    def reset(self) -> None:
        """Nothing to reset."""

    def __call__(self, obs, reward=0.0):
        return self.act(obs)


def jax_laps(out: Path, seconds: float) -> list[dict]:
    """Every exported policy and the prior on the JAX env from the grid, at rest, for
    ``seconds``: first lap, laps, off-track steps, top speed, when the env ended it."""
    import jax
    import jax.numpy as jnp

    import corerl_jax
    from corerl_jax.extend import make_env
    from corerl_jax.learners import episode_stats
    from corerl_jax.policies import step as step_lib
    from envs_jax import racecar

    res = corerl_jax.load(out)
    cfg_env = res.meta["config"]["env"]
    env = make_env(cfg_env["name"], {**cfg_env["params"], "max_seconds": seconds})
    x0 = racecar.initial_state(env.params, env.params.start_s, 0.0, 0.0, 0.0)

    def roll(act):
        def step(carry, _):
            es, acts, stats, alive, t_end = carry
            acts, u = act(acts, es.obs, es.reward)
            nxt = env.step(es, u)
            stats = episode_stats.update(env, stats, env.step_stats(
                es.pipeline_state, u, nxt.pipeline_state), alive)
            t_end = jnp.where(alive & (nxt.done > 0), nxt.pipeline_state[racecar.STEP], t_end)
            return (nxt, acts, stats, alive & (nxt.done == 0), t_end), None

        def run(acts):
            es = env.reset_to(x0)
            init = (es, acts, episode_stats.init(env), jnp.array(True),
                    jnp.float32(env.episode_steps))
            (_, _, stats, _, t_end), _ = jax.lax.scan(step, init, None, env.episode_steps)
            return stats, t_end * env.params.dt
        return run

    def row(variant, seed, stats, t_end):
        lap = float(stats["lap_time"])
        return {"variant": variant, "seed": seed, "jax_lap_s": lap if math.isfinite(lap)
                else math.nan, "jax_laps": int(math.isfinite(lap)),
                "jax_off_track_steps": int(stats["off_track_steps"]),
                "jax_top_speed_kmh": float(stats["top_speed_kmh"]), "jax_end_s": float(t_end)}

    rows = []
    run_policy = None
    for rec in res.policies:
        pol = res.policy(rec["variant"], rec["seed"])
        if run_policy is None:
            step = step_lib.step_fn(pol.agent)

            def act(acts, obs, reward):
                (ts, hp, prior, episode), carry = acts
                carry, u = step(pol.agent, ts, hp, prior, episode, carry, obs, reward)
                return ((ts, hp, prior, episode), carry), u
            run_policy = jax.jit(roll(act))
            prior = pol._args[2]
        stats, t_end = run_policy((pol._args, pol._carry0))
        rows.append(row(rec["variant"], rec["seed"], stats, t_end))
    prior_stats, t_end = jax.jit(roll(lambda a, obs, r: (a, prior(obs))))(jnp.zeros(()))
    rows.append(row(PRIOR, 0, prior_stats, t_end))
    return rows


def race_all(out: Path, laps: int, port: int, startup_wait: float) -> None:
    """``race OUT --all --laps N``, then the prior alone, appended to race.csv."""
    from corerl_jax.policies import Export
    from corerl_jax.torcs import race, race_table
    from corerl_jax.torcs.client import ScrClient
    from corerl_jax.torcs.env import TorcsEnv
    from corerl_jax.torcs.launcher import ServerLauncher

    args = ["--all", "--laps", str(laps), "--port", str(port),
            "--startup-wait", str(startup_wait)]
    with server_lock():
        if race.main([str(out), *args]) != 0:
            raise SystemExit("racecar_torcs_transfer: the race failed (see above)")
        pol = PriorPolicy(Export(out).policy(*_first(out))._args[2])
        pol.act(race.export_zero_obs(Export(out).meta))
        launcher = ServerLauncher(os.environ[race.ENV_COMMAND], startup_wait_s=startup_wait)
        env = TorcsEnv(ScrClient(port=port, timeout_s=2.0, retries=10),
                       max_seconds=race.LAP_BUDGET_S * laps, relaunch=launcher)
        try:
            launcher.start()
            t0 = time.perf_counter()
            got = race.drive(env, pol, laps, race.LAP_BUDGET_S * laps, False)
        finally:
            env.close()
            launcher.stop()
    run = {"variant": PRIOR, "lam_mode": PRIOR, "lam": None, "seed": 0, "point": {}}
    row = got["record"].row(run, laps, got["laps"], got["race_time"], got["steps"],
                            got["stale"], got["end"], time.perf_counter() - t0)
    print(race._line(1, 1, run, row))
    path = out / race_table.RACE_FILE
    rows = [*race_table.read_csv(path), row]
    race_table.write_csv(path, rows)


def _first(out: Path) -> tuple[str, int]:
    import corerl_jax

    rec = corerl_jax.load(out).policies[0]
    return rec["variant"], rec["seed"]


def _mean(xs) -> float:
    xs = [x for x in xs if isinstance(x, float | int) and math.isfinite(x)]
    return sum(xs) / len(xs) if xs else math.nan


def _f(x: float, digits: int = 1) -> str:
    return "–" if not math.isfinite(x) else f"{x:.{digits}f}"


def transfer_rows(jax_rows: list[dict], race_rows: list[dict]) -> list[dict]:
    """Per variant (the prior last): JAX and real first laps, the gap, finished shares,
    off-track and damage events."""
    from corerl_jax.torcs.race_table import laps_of

    def num(x):
        return float(x) if x not in ("", None) else math.nan

    jax_by = {(r["variant"], int(r["seed"])): r for r in jax_rows}
    out = []
    for variant in dict.fromkeys(r["variant"] for r in race_rows):
        rs = [r for r in race_rows if r["variant"] == variant]
        js = [jax_by.get((variant, int(r["seed"]))) for r in rs]
        real1 = [laps_of(r)[0] if laps_of(r) else math.nan for r in rs]
        jax1 = [num(j["jax_lap_s"]) if j else math.nan for j in js]
        gaps = [b - a for a, b in zip(jax1, real1, strict=True)
                if math.isfinite(a) and math.isfinite(b)]
        out.append({
            "variant": variant, "runs": len(rs),
            "jax_lap": _mean(jax1), "jax_lapped": sum(math.isfinite(x) for x in jax1),
            "real_lap1": _mean(real1), "real_lapped": sum(math.isfinite(x) for x in real1),
            "real_mean_lap": _mean([t for r in rs for t in laps_of(r)]),
            "gap": _mean(gaps), "gap_pct": _mean([100 * g / a for g, a in zip(
                gaps, [a for a, b in zip(jax1, real1, strict=True)
                       if math.isfinite(a) and math.isfinite(b)], strict=True)]),
            "n_gap": len(gaps),
            "finished": sum(int(r["finished"]) for r in rs) / len(rs),
            "off_events": sum(int(r["off_track_events"]) for r in rs),
            "runs_off": sum(int(r["off_track_events"]) > 0 for r in rs),
            "damage": sum(int(r["damage_events"]) for r in rs),
            "max_tp": _mean([num(r["max_abs_track_pos"]) for r in rs]),
            "jax_off": sum(int(j["jax_off_track_steps"]) > 0 for j in js if j),
        })
    return out


def report_text(rows: list[dict], meta: dict, commands: list[str], laps: int) -> str:
    """The generated part of the report."""
    head = ("| variant | runs | JAX lap 1 (s) [runs with a lap] | real lap 1 (s) [runs] |"
            " gap real - JAX (s, %) [runs] | real mean lap (s) | finished | off-track"
            " entries (runs) | damage events | mean max abs(trackPos) | JAX runs off track |")
    lines = ["# The racecar from JAX to a real TORCS: does the prior's weight make transfer"
             " safer?", "",
             f"Every policy trained on the JAX CG Speedway 1 (`g-track-1`), then raced {laps}"
             " laps on a real TORCS 1.3.7 + SCR server (lock-step), with the PID prior alone"
             " as the reference. Lap 1 starts on the grid, from rest (TORCS' first lap; the"
             " JAX env's `lap_time`).", "", "## Commands", "", "```sh",
             *commands, "```", "", "## Transfer, per variant", "", head,
             "|" + " --- |" * 11]
    for r in rows:
        lines.append(
            f"| {r['variant']} | {r['runs']} | {_f(r['jax_lap'])} [{r['jax_lapped']}] |"
            f" {_f(r['real_lap1'])} [{r['real_lapped']}] | {_f(r['gap'])},"
            f" {_f(r['gap_pct'])} % [{r['n_gap']}] | {_f(r['real_mean_lap'])} |"
            f" {100 * r['finished']:.0f} % | {r['off_events']} ({r['runs_off']}) |"
            f" {r['damage']} | {_f(r['max_tp'], 2)} | {r['jax_off']} |")
    lines += ["", "JAX lap 1: the exported policy on the JAX env from the grid at rest, the race's"
              " time budget, the env's own end rules (an off-track ends it). Real: `race.csv`;"
              " a run finishes when it completes its laps within the budget; leaving the track"
              " does not end it there. Gap: real minus JAX over the runs with both laps.", "",
              f"Training: {meta.get('train', '')}", ""]
    return "\n".join(lines)


def write_csv(path: Path, rows: list[dict], columns) -> None:
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(columns))
        w.writeheader()
        w.writerows(rows)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    p.add_argument("--seed", type=int, default=4747, help="base seed of the sweep (fresh)")
    p.add_argument("--episodes", type=int, help="episodes per run (the config's: 50)")
    p.add_argument("--laps", type=int, default=2)
    p.add_argument("--port", type=int, default=3001)
    p.add_argument("--startup-wait", type=float, default=3.0)
    p.add_argument("--out", type=Path, default=Path(DEFAULT_OUT))
    p.add_argument("--report", type=Path, default=ROOT / "benchmarks" / "reports")
    p.add_argument("--results", type=Path, help="an earlier sweep of the study: no training")
    p.add_argument("--summary-only", action="store_true",
                   help="report on OUT's stored jax_laps.csv and race.csv")
    p.add_argument("--smoke", action="store_true", help="the tests' tiny sizes, seconds")
    a = p.parse_args(argv)
    from benchmarks.studies.reproduce_cartpole_ddpg import write_report
    from corerl_jax.torcs import race, race_table

    out = a.results or a.out
    info_path = out / "study.txt"
    if not a.summary_only:
        if not os.environ.get(race.ENV_COMMAND):
            print(f"racecar_torcs_transfer: set {race.ENV_COMMAND} (a TORCS server) or pass"
                  " --summary-only", file=sys.stderr)
            return 2
        train_line = (info_path.read_text().strip() if info_path.exists()
                      else f"an earlier sweep ({a.results})")
        if a.results is None:
            cfg = study_config(a.smoke, a.episodes)
            load = os.getloadavg()[0]
            seconds = train(cfg, out, a.seed)
            train_line = (f"{cfg['sweep']['episodes']} episodes of"
                          f" {cfg['env']['params']['max_seconds']:g} s, {cfg['sweep']['seeds']}"
                          f" seeds from seed {a.seed}, in {seconds / 60:.1f} min on this CPU"
                          f" (1-minute load {load:.1f} at the start,"
                          f" {os.getloadavg()[0]:.1f} at the end)")
        info_path.write_text(train_line + "\n")
        jax_rows = jax_laps(out, race.LAP_BUDGET_S * a.laps)
        write_csv(out / JAX_FILE, jax_rows, JAX_COLUMNS)
        race_all(out, a.laps, a.port, a.startup_wait)
    with open(out / JAX_FILE, newline="") as f:
        jax_rows = list(csv.DictReader(f))
    race_rows = race_table.read_csv(out / race_table.RACE_FILE)
    rows = transfer_rows(jax_rows, race_rows)
    commands = [
        "export TORCS_DATA_DIR=/usr/local/share/games/torcs  # TORCS' data (g-track-1)",
        'export CORERL_TORCS_COMMAND="torcs-scr -r /path/to/practice_cg1.xml -nofuel'
        ' -nodamage"',
        f"python benchmarks/studies/racecar_torcs_transfer.py --seed {a.seed}"
        + (f" --episodes {a.episodes}" if a.episodes else "") + f" --laps {a.laps}",
        "# which trains into runs/racecar_torcs_transfer, times the JAX laps and races as",
        f"#   python -m corerl_jax.torcs.race {DEFAULT_OUT} --all --laps {a.laps}",
        "# the report again from the stored jax_laps.csv and race.csv:",
        "python benchmarks/studies/racecar_torcs_transfer.py --summary-only",
    ]
    train_line = info_path.read_text().strip() if info_path.exists() else ""
    text = report_text(rows, {"train": train_line}, commands, a.laps)
    a.report.mkdir(parents=True, exist_ok=True)
    write_report(a.report / REPORT, text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
