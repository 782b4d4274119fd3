"""``python -m corerl_jax.torcs.race OUT [--variant V --seed S | --all] --laps N``.

Drives a sweep's exported policies (:mod:`corerl_jax.policies`) on a TORCS server, one
run after another, through :class:`~.launcher.ServerLauncher` (lock-step) and
:class:`~.env.TorcsEnv`, whose observation is the JAX racecar's. Writes OUT/race.csv and
OUT/race_summary.csv (:mod:`.race_table`) and prints the summary. The server command is
``CORERL_TORCS_COMMAND``; without it, or with a bad variant or seed, the command refuses in
one line (exit 2) before jax is imported.
"""

from __future__ import annotations

import argparse
import os
import signal
import sys
import time
from pathlib import Path

from corerl_jax.sweep import export
from corerl_jax.torcs import race_table

ENV_COMMAND = "CORERL_TORCS_COMMAND"
LAP_BUDGET_S = 130.0  # race time allowed per lap before a run is stopped unfinished
ENDS = ("backwards",)  # TorcsEnv's rules that end a race; off track and stalls drive on


def build_parser() -> argparse.ArgumentParser:
    """The command's flags (docs/torcs.md, "Train in JAX, race in TORCS")."""
    p = argparse.ArgumentParser(
        prog="python -m corerl_jax.torcs.race",
        description="Race a sweep's exported policies on a TORCS server (docs/torcs.md)."
                    f" The server command is ${ENV_COMMAND}.")
    p.add_argument("out", type=Path, help="the sweep's output folder (policies.json)")
    which = p.add_mutually_exclusive_group(required=True)
    which.add_argument("--all", action="store_true", help="every exported run")
    which.add_argument("--variant", help="one variant, e.g. lam=5 or adaptive (with --seed)")
    p.add_argument("--seed", type=int, help="the run's seed index (with --variant)")
    p.add_argument("--point", type=int, help="the axis point's index (sweeps with axes)")
    p.add_argument("--laps", type=int, default=2, help="laps to finish (default 2)")
    p.add_argument("--max-seconds", type=float,
                   help=f"race time before a run stops unfinished (default {LAP_BUDGET_S:g}"
                        " s per lap)")
    p.add_argument("--stop-off-track", action="store_true",
                   help="end a run when it leaves the track, as training episodes end")
    p.add_argument("--host", default="localhost")
    p.add_argument("--port", type=int, default=3001, help="the scr_server car's UDP port")
    p.add_argument("--startup-wait", type=float, default=3.0, metavar="S",
                   help="seconds the server gets to start (default 3)")
    p.add_argument("--timeout", type=float, default=2.0, metavar="S",
                   help="seconds per wait for the server (10 waits, default 2)")
    return p


def selected_runs(meta: dict, args, where: str) -> list[dict]:
    """The runs to race; ValueError (one line) for a bad variant, seed or point."""
    if not args.all:
        if args.seed is None:
            raise ValueError("--variant needs --seed")
        return [export.find_run(meta, args.variant, args.seed, args.point, where=where)]
    if args.seed is not None:
        raise ValueError("--seed goes with --variant, not --all")
    if args.point is None:
        return meta["runs"]
    points = export.points_of(meta)
    if not 0 <= args.point < len(points):
        raise ValueError(f"{where}--point {args.point} is not in 0..{len(points) - 1}")
    return [r for r in meta["runs"] if r["point"] == points[args.point]]


def drive(env, policy, laps: int, max_seconds: float, stop_off_track: bool) -> dict:
    """One race: ``policy`` from the start until ``laps`` laps, the time limit or a rule of
    :data:`ENDS`; the record's tallies and how it ended."""
    import numpy as np

    record = race_table.RaceRecord()
    env.max_seconds = max_seconds
    stale0 = env.client.stale
    obs, info = env.reset()
    policy.reset()
    record.update(info["sensors"])
    reward, steps, end = 0.0, 0, "time_limit"
    while True:
        obs, reward, terminated, truncated, info = env.step(np.asarray(policy(obs, reward)))
        steps += 1
        if "sensors" in info:
            record.update(info["sensors"])
        if len(info["laps"]) >= laps:
            end = "finished"
            break
        if info.get("event") or info.get("relaunched"):
            end = info.get("event") or "server_lost"
            break
        reason = info.get("reason", "")
        if terminated and (reason in ENDS or (stop_off_track and reason == "off_track")):
            end = reason
            break
        if truncated:
            break
    return {"record": record, "laps": list(info["laps"]), "race_time": info["race_time"],
            "steps": steps, "stale": env.client.stale - stale0, "end": end}


def _line(i: int, n: int, run: dict, row: dict) -> str:
    laps = row["lap_times"].replace(";", ", ") or "none"
    return (f"[{i}/{n}] {run['variant']} seed {run['seed']}: {row['laps_done']}/"
            f"{row['laps_target']} laps ({laps} s), top {row['top_speed_kmh']} km/h, max"
            f" |trackPos| {row['max_abs_track_pos']}, off track {row['off_track_events']},"
            f" damage {row['damage_events']}, end {row['end']} ({row['wall_s']} s)")


def race(out: Path, runs: list[dict], args, command: str, log=print,
         rows: list[dict] | None = None) -> list[dict]:
    """Race ``runs`` one after another on one launcher (a fresh server per run), appending
    each run's row to ``rows`` as it ends (a stop keeps the finished ones)."""
    from corerl_jax.policies import Export
    from corerl_jax.torcs.client import ScrClient
    from corerl_jax.torcs.env import TorcsEnv
    from corerl_jax.torcs.launcher import ServerLauncher

    exported = Export(out)
    max_s = args.max_seconds or LAP_BUDGET_S * args.laps
    launcher = ServerLauncher(command, startup_wait_s=args.startup_wait)
    env = TorcsEnv(ScrClient(host=args.host, port=args.port, timeout_s=args.timeout,
                             retries=10), max_seconds=max_s, relaunch=launcher)
    rows = [] if rows is None else rows
    try:
        launcher.start()
        for i, run in enumerate(runs, 1):
            policy = exported.policy(run["variant"], run["seed"], _index(exported.meta, run))
            policy.act(export_zero_obs(exported.meta))  # compiled before the server waits
            t0 = time.perf_counter()
            got = drive(env, policy, args.laps, max_s, args.stop_off_track)
            row = got["record"].row(run, args.laps, got["laps"], got["race_time"],
                                    got["steps"], got["stale"], got["end"],
                                    time.perf_counter() - t0)
            rows.append(row)
            log(_line(i, len(runs), run, row))
    finally:
        env.close()
        launcher.stop()
    return rows


def export_zero_obs(meta: dict):
    """A zero observation of the export's size (the warm-up call)."""
    import numpy as np

    return np.zeros(meta["env"]["observation_size"], np.float32)


def _index(meta: dict, run: dict) -> int | None:
    points = export.points_of(meta)
    return points.index(run["point"]) if len(points) > 1 else None


def main(argv: list[str] | None = None) -> int:
    """0: raced (race.csv written); 2: no server command, a bad folder, variant or seed;
    130 / 143 after Ctrl-C / SIGTERM: the server stopped, the finished runs written."""
    args = build_parser().parse_args(argv)
    command = os.environ.get(ENV_COMMAND, "").strip()
    if not command:
        print(f"race: no TORCS server: set {ENV_COMMAND} to the command that starts one"
              " (docs/torcs.md)", file=sys.stderr)
        return 2
    if args.laps < 1:
        print(f"race: --laps must be >= 1, got {args.laps}", file=sys.stderr)
        return 2
    try:
        meta = export.read_meta(args.out)
        runs = selected_runs(meta, args, where=f"{args.out}: ")
    except (FileNotFoundError, ValueError) as e:
        print(f"race: {e}", file=sys.stderr)
        return 2
    print(f"race: {len(runs)} run(s) of {args.out}, {args.laps} lap(s) each, on {command!r}")
    rows: list[dict] = []
    status = 0
    previous = signal.signal(signal.SIGTERM, _stop)  # SIGTERM as Ctrl-C: the server stops
    try:
        race(args.out, runs, args, command, rows=rows)
    except KeyboardInterrupt as e:
        status = 128 + (e.args[0] if e.args else signal.SIGINT)
        print(f"race: stopped after {len(rows)} of {len(runs)} run(s); the server was"
              " stopped", file=sys.stderr)
    finally:
        signal.signal(signal.SIGTERM, previous)
    if not rows:
        return status
    csv_path = race_table.write_csv(args.out / race_table.RACE_FILE, rows)
    summary = race_table.summarize(rows)
    race_table.write_summary(args.out / race_table.SUMMARY_FILE, summary)
    print(race_table.summary_table(summary))
    print(f"race: wrote {csv_path} and {args.out / race_table.SUMMARY_FILE}"
          + (f" ({len(rows)} of {len(runs)} runs)" if status else ""))
    return status


def _stop(signum, frame):
    raise KeyboardInterrupt(signum)


if __name__ == "__main__":
    sys.exit(main())
