"""What a race records per run (:class:`RaceRecord`), race.csv, and its summary per variant.

Plain Python (no jax): the race CLI writes these, the transfer study reads them back.
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterable, Mapping
from pathlib import Path

RACE_FILE = "race.csv"
SUMMARY_FILE = "race_summary.csv"
COLUMNS = ("variant", "lam_mode", "lam", "seed", "point", "laps_target", "laps_done",
           "finished", "lap_times", "mean_lap_s", "best_lap_s", "race_time_s",
           "top_speed_kmh", "max_abs_track_pos", "off_track_events", "off_track_steps",
           "damage_events", "damage", "steps", "stale", "end", "wall_s")
SUMMARY_COLUMNS = ("variant", "lam_mode", "lam", "runs", "finished_share", "mean_lap_s",
                   "laps_timed", "mean_best_lap_s", "off_track_events", "runs_off_track",
                   "damage_events", "max_abs_track_pos")


class RaceRecord:
    """The running tallies of one run's race, fed one SCR sensor dict per tick."""

    def __init__(self):
        self.top_speed = 0.0
        self.max_tp = 0.0
        self.off_events = self.off_steps = self.damage_events = 0
        self.damage = None
        self._off = False

    def update(self, sensors: Mapping) -> None:
        """Take one tick's sensors: speed, |trackPos|, an off-track entry, damage growth."""
        self.top_speed = max(self.top_speed, float(sensors.get("speedX", 0.0)))
        tp = abs(float(sensors.get("trackPos", 0.0)))
        self.max_tp = max(self.max_tp, tp)
        off = tp > 1.0
        self.off_events += int(off and not self._off)  # an entry, not every tick off
        self.off_steps += int(off)
        self._off = off
        damage = float(sensors.get("damage", 0.0))
        if self.damage is not None and damage > self.damage:
            self.damage_events += 1
        self.damage = damage

    def row(self, run: Mapping, laps_target: int, laps: list[float], race_time: float,
            steps: int, stale: int, end: str, wall_s: float) -> dict:
        """race.csv's row of ``run`` (a policies.json record) after its race."""
        done = laps[:laps_target]
        return {
            "variant": run["variant"], "lam_mode": run["lam_mode"],
            "lam": "" if run["lam"] is None else run["lam"], "seed": run["seed"],
            "point": ";".join(f"{k}={v}" for k, v in sorted(run.get("point", {}).items())),
            "laps_target": laps_target, "laps_done": len(done),
            "finished": int(len(done) >= laps_target),
            "lap_times": ";".join(f"{t:.3f}" for t in done),
            "mean_lap_s": _fmt(sum(done) / len(done)) if done else "",
            "best_lap_s": _fmt(min(done)) if done else "",
            "race_time_s": _fmt(race_time), "top_speed_kmh": _fmt(self.top_speed),
            "max_abs_track_pos": _fmt(self.max_tp), "off_track_events": self.off_events,
            "off_track_steps": self.off_steps, "damage_events": self.damage_events,
            "damage": _fmt(self.damage or 0.0), "steps": steps, "stale": stale, "end": end,
            "wall_s": _fmt(wall_s),
        }


def _fmt(x: float) -> str:
    return "" if x is None or not math.isfinite(x) else f"{x:.4g}" if abs(x) < 1 else f"{x:.3f}"


def write_csv(path: Path, rows: Iterable[Mapping], columns=COLUMNS) -> Path:
    """Write ``rows`` with ``columns`` (in that order) to ``path``."""
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(columns))
        w.writeheader()
        for r in rows:
            w.writerow({c: r.get(c, "") for c in columns})
    return path


def read_csv(path: Path, columns=COLUMNS) -> list[dict]:
    """race.csv's rows (or ``columns``' file's) as dicts of strings; ValueError naming a
    missing column."""
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
        missing = [c for c in columns if rows and c not in rows[0]]
    if missing:
        raise ValueError(f"{path}: not a race.csv, it lacks the column(s) {missing}")
    return rows


def _num(x) -> float:
    return float(x) if x not in ("", None) else math.nan


def _mean(xs: list[float]) -> float:
    xs = [x for x in xs if math.isfinite(x)]
    return sum(xs) / len(xs) if xs else math.nan


def laps_of(row: Mapping) -> list[float]:
    """The completed lap times of a race.csv row (s)."""
    return [float(t) for t in str(row.get("lap_times", "")).split(";") if t]


def summarize(rows: list[Mapping]) -> list[dict]:
    """One row per variant, in first-seen order: the share of runs that finished, the mean
    over every completed lap of its runs, the mean best lap, off-track entries (sum), runs
    that left the track, damage events (sum) and the mean largest |trackPos|."""
    out = []
    for variant in dict.fromkeys(r["variant"] for r in rows):
        rs = [r for r in rows if r["variant"] == variant]
        laps = [t for r in rs for t in laps_of(r)]
        out.append({
            "variant": variant, "lam_mode": rs[0]["lam_mode"], "lam": rs[0]["lam"],
            "runs": len(rs),
            "finished_share": sum(int(r["finished"]) for r in rs) / len(rs),
            "mean_lap_s": _mean(laps), "laps_timed": len(laps),
            "mean_best_lap_s": _mean([_num(r["best_lap_s"]) for r in rs]),
            "off_track_events": sum(int(r["off_track_events"]) for r in rs),
            "runs_off_track": sum(int(r["off_track_events"]) > 0 for r in rs),
            "damage_events": sum(int(r["damage_events"]) for r in rs),
            "max_abs_track_pos": _mean([_num(r["max_abs_track_pos"]) for r in rs]),
        })
    return out


def summary_table(summary: list[Mapping]) -> str:
    """The summary as a Markdown table (what the CLI prints)."""
    head = ("| variant | runs | finished | mean lap (s) | laps timed | mean best lap (s) |"
            " off-track events (runs) | damage events | mean max abs(trackPos) |")
    lines = [head, "|" + " --- |" * 9]
    for s in summary:
        lines.append(
            f"| {s['variant']} | {s['runs']} | {100 * s['finished_share']:.0f} % |"
            f" {_show(s['mean_lap_s'])} | {s['laps_timed']} | {_show(s['mean_best_lap_s'])} |"
            f" {s['off_track_events']} ({s['runs_off_track']}) | {s['damage_events']} |"
            f" {_show(s['max_abs_track_pos'], 2)} |")
    return "\n".join(lines)


def _show(x: float, digits: int = 1) -> str:
    return "-" if not math.isfinite(x) else f"{x:.{digits}f}"


def write_summary(path: Path, summary: list[Mapping]) -> Path:
    """race_summary.csv (numbers as written by :func:`summarize`, NaN left empty)."""
    rows = [{k: (_fmt(v) if isinstance(v, float) else v) for k, v in s.items()}
            for s in summary]
    return write_csv(path, rows, SUMMARY_COLUMNS)
