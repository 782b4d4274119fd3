"""OpenACC CSV recordings (JRC's car-following database) as car-following episodes.

The layout (five header lines ``Date``, ``Vehicle_order``, ``Number_of_vehicles``, ``ACC``,
``Distance_setting``, then a table ``Time, Speed<i>, E<i>, N<i>, ..., IVS<i>, ...``) varies
between campaigns: the leader may have its own columns (``Speed1``, ``IVS1``), some vehicles
have no columns at all, some have speed and E/N positions but no ``IVS`` column.

``IVS<i>`` is the bumper-to-bumper gap between vehicle ``i`` and vehicle ``i + 1`` BEHIND
it. That is a reading of the files, checked by physics rather than taken from a document:
d(IVS_i)/dt follows ``Speed_i - Speed_{i+1}`` (and not ``Speed_{i-1} - Speed_i``), and IVS_i
is the E/N distance of vehicles i and i+1 minus about one car length. Every kept window
passes :func:`envs_jax.car_data.checks.window_kinematics_ok`, so a wrong pairing cannot
produce episodes silently.

Chains are 5 consecutive vehicles in which every adjacent pair has a gap: from its IVS
column, or else from the two vehicles' E/N positions, ``hypot(dE, dN) - offset``, with the
offset (about a car length) calibrated in the same file as the median of
``hypot(dE, dN) - IVS`` over the pairs that have both.
"""

from __future__ import annotations

import csv
import re
from pathlib import Path

import numpy as np

from envs_jax.car_data.checks import check_episodes, kinematic_stats, window_kinematics_ok
from envs_jax.car_data.layout import (
    EPISODE_ROWS,
    N_CARS,
    N_COLUMNS,
    SAMPLE_DT,
    DataReport,
    FileReport,
)

HEADER_KEYS = ("Date", "Vehicle_order", "Number_of_vehicles", "ACC", "Distance_setting")
DROP_REASONS = ("time_gap", "missing_values", "negative_spacing", "outlier", "kinematics")
DRIVING = ("human", "acc", "both")  # which files a study uses, by their ACC header
# Outlier limits (see docs/car_following.md): a window is dropped when any is exceeded.
MAX_SPEED = 60.0  # m/s
MAX_ABS_ACCEL = 10.0  # m/s^2, from differences of the recorded speed
MAX_SPACING = 250.0  # m, not car following any more
TIME_TOLERANCE = 0.2  # relative deviation of a sample interval from the median
_COLUMN = re.compile(r"^(Speed|E|N|IVS)(\d+)$")


class OpenAccTable:
    """One OpenACC file: its header flags and its columns per vehicle number.

    Attributes:
      path: the file.
      acc: True when the header says ``ACC,1`` (followers on ACC).
      distance_setting: the header's ``Distance_setting`` (``""`` when empty).
      time: ``[n]`` seconds.
      speed, east, north: vehicle -> ``[n]`` (m/s, m, m).
      spacing: ``IVS_i``: vehicle i -> ``[n]``, the gap between vehicle i and vehicle i + 1.
      truncated: ``""``, or which last row was cut mid-row and left out.
      nan_cells: cells written as ``NaN`` text (read as missing values).
    """

    def __init__(self, path, acc, distance_setting, time, speed, east, north, spacing,
                 truncated="", nan_cells=0):
        self.path, self.acc, self.distance_setting = path, acc, distance_setting
        self.time, self.speed, self.east, self.north = time, speed, east, north
        self.spacing, self.truncated, self.nan_cells = spacing, truncated, nan_cells

    def series(self) -> dict:
        """Every column as ``{(quantity, vehicle): [n]}``, for resampling in one place."""
        out = {}
        for q, d in (("Speed", self.speed), ("E", self.east), ("N", self.north),
                     ("IVS", self.spacing)):
            out.update({(q, i): col for i, col in d.items()})
        return out


def _header_flags(path: Path, rows: list) -> tuple[bool, str]:
    """``(acc, distance_setting)`` of the five header lines; errors name the line."""
    for i, key in enumerate(HEADER_KEYS):
        if not rows[i] or rows[i][0].strip() != key:
            raise ValueError(f"{path}: line {i + 1}: expected the header key {key!r},"
                             f" got {(rows[i] or [''])[0]!r} (is this an OpenACC file?)")
    acc_cell = rows[3][1].strip() if len(rows[3]) > 1 else ""
    if acc_cell not in ("0", "1"):
        raise ValueError(f"{path}: line 4: ACC: expected 0 (human driving) or 1 (ACC on),"
                         f" got {acc_cell!r}")
    setting = rows[4][1].strip() if len(rows[4]) > 1 else ""
    return acc_cell == "1", setting


def _parse_table(path: Path, header: list, rows: list) -> tuple[np.ndarray, str, int]:
    """``(values [rows, columns], truncated, nan_cells)`` of the table (empty cells NaN).

    A LAST row with fewer fields than the header was cut mid-row (a file copied or
    written only in part): its last cell may be a cut number, so the row is left out and
    ``truncated`` says so. ``nan_cells`` counts cells written as ``NaN`` text (read as
    missing values, like empty cells). Other errors name the line and column.
    """
    width = len(header)
    truncated = ""
    if rows and 0 < len(rows[-1]) < width:
        truncated = (f"line {len(rows) + 6}: {len(rows[-1])} of {width} fields (the file"
                     " ends mid-row); that row is left out")
        rows = rows[:-1]
    values = np.full((len(rows), width), np.nan)
    nan_cells = 0
    for r, row in enumerate(rows):
        if len(row) > width and any(c.strip() for c in row[width:]):
            raise ValueError(f"{path}: line {r + 7}: {len(row)} fields, header has {width}")
        for c, cell in enumerate(row[:width]):
            cell = cell.strip()
            if cell:
                try:
                    values[r, c] = float(cell)
                except ValueError:
                    raise ValueError(f"{path}: line {r + 7}, column {header[c]!r}: not a"
                                     f" number: {cell!r}") from None
                nan_cells += bool(np.isnan(values[r, c]))
    return values, truncated, nan_cells


def read_openacc_csv(path: str | Path) -> OpenAccTable:
    """Parse an OpenACC CSV (five header lines, then the table; empty cells -> NaN)."""
    path = Path(path)
    try:
        with path.open(newline="") as f:
            rows = list(csv.reader(f))
    except (OSError, UnicodeDecodeError) as e:
        raise ValueError(f"{path}: cannot read ({getattr(e, 'strerror', None) or e})") from None
    acc, setting = _header_flags(path, rows + [[]] * 5)
    if len(rows) < 7:
        raise ValueError(f"{path}: too short for an OpenACC file (5 header lines + table)")
    header = [h.strip() for h in rows[5]]
    while header and not header[-1]:
        header.pop()  # a trailing comma
    if not header or header[0] != "Time":
        raise ValueError(f"{path}: line 6: expected the table header starting with 'Time'")
    values, truncated, nan_cells = _parse_table(path, header, rows[6:])
    cols = {"Speed": {}, "E": {}, "N": {}, "IVS": {}}
    for c, name in enumerate(header[1:], start=1):
        m = _COLUMN.match(name)
        if m:
            into = cols[m.group(1)]
            if int(m.group(2)) in into:
                raise ValueError(f"{path}: line 6: column {name!r} appears twice")
            into[int(m.group(2))] = values[:, c]
    if not cols["Speed"]:
        raise ValueError(f"{path}: line 6: no Speed<i> column")
    return OpenAccTable(str(path), acc, setting, values[:, 0], cols["Speed"], cols["E"],
                        cols["N"], cols["IVS"], truncated, nan_cells)


def resample_10hz(table: OpenAccTable) -> tuple[np.ndarray, dict, np.ndarray]:
    """The table on a 0.1 s grid: ``(time [m], series, jump [m - 1])``.

    ``series`` is :meth:`OpenAccTable.series` on the grid. ``jump[k]`` is True when
    samples ``k`` and ``k + 1`` are not one 0.1 s apart in the recording (a time gap). A
    file already at 10 Hz is returned as it is (its sample intervals checked); otherwise
    columns are linearly interpolated onto the grid and grid intervals that fall in a
    recording gap are marked (NaN cells propagate).
    """
    t, series = table.time, table.series()
    if not np.all(np.isfinite(t)):
        bad = int(np.argmax(~np.isfinite(t)))
        raise ValueError(f"{table.path}: column 'Time': not a number at line {bad + 7}")
    dts = np.diff(t)
    if np.any(dts <= 0):
        bad = int(np.argmax(dts <= 0))
        raise ValueError(f"{table.path}: column 'Time' is not increasing at line {bad + 8}")
    median = float(np.median(dts))
    if abs(median - SAMPLE_DT) <= TIME_TOLERANCE * SAMPLE_DT:
        return t, series, np.abs(dts - SAMPLE_DT) > TIME_TOLERANCE * SAMPLE_DT
    grid = t[0] + SAMPLE_DT * np.arange(int(np.floor((t[-1] - t[0]) / SAMPLE_DT)) + 1)
    seg = np.clip(np.searchsorted(t, grid, side="right") - 1, 0, len(t) - 2)
    in_gap = dts[seg] > (1.0 + TIME_TOLERANCE) * median
    return grid, {k: np.interp(grid, t, v) for k, v in series.items()}, in_gap[:-1] | in_gap[1:]


def position_offset(series: dict) -> float:
    """Median of ``hypot(dE, dN) - IVS_i`` over the pairs that have both (NaN if none):
    the offset that turns two vehicles' E/N distance into their bumper-to-bumper gap."""
    diffs = []
    for (q, i), ivs in series.items():
        if q == "IVS" and all(k in series for k in (("E", i), ("N", i), ("E", i + 1),
                                                    ("N", i + 1))):
            dist = np.hypot(series["E", i] - series["E", i + 1],
                            series["N", i] - series["N", i + 1])
            diffs.append(dist - ivs)
    if not diffs:
        return float("nan")
    d = np.concatenate(diffs)
    return float(np.nanmedian(d)) if np.any(np.isfinite(d)) else float("nan")


def adjacent_gaps(series: dict) -> tuple[dict, tuple[str, ...], tuple[str, ...]]:
    """Gaps of adjacent vehicles: ``(gaps, from_positions, unusable)``.

    ``gaps`` maps vehicle ``i`` -> ``[m]``, the gap between vehicles ``i`` and ``i + 1``
    (both with a speed column); ``from_positions`` names the pairs whose gap came from E/N
    positions; ``unusable`` says, per vehicle or pair, why it cannot be in a chain.
    """
    speed = sorted(i for q, i in series if q == "Speed")
    offset = position_offset(series)
    gaps, from_pos, unusable = {}, [], []
    for i in range(speed[0], speed[-1] + 1):
        if i not in speed:
            unusable.append(f"vehicle {i}: no speed column")
            continue
        if i + 1 not in speed:
            continue
        has_pos = all(k in series for k in (("E", i), ("N", i), ("E", i + 1), ("N", i + 1)))
        if ("IVS", i) in series:
            gaps[i] = series["IVS", i]
        elif has_pos and np.isfinite(offset):
            gaps[i] = np.hypot(series["E", i] - series["E", i + 1],
                               series["N", i] - series["N", i + 1]) - offset
            from_pos.append(f"vehicles {i}-{i + 1}")
        else:
            why = "no pair with both IVS and E/N to calibrate" if has_pos else \
                "no E/N positions of both"
            unusable.append(f"vehicles {i}-{i + 1}: no IVS{i} column and {why}")
    return gaps, tuple(from_pos), tuple(unusable)


def chains(gaps: dict) -> list[tuple[int, ...]]:
    """Every run of 5 consecutive vehicles in which each adjacent pair has a gap."""
    return [tuple(range(first, first + N_CARS)) for first in sorted(gaps)
            if all(c in gaps for c in range(first, first + N_CARS - 1))]


def window_verdict(v: np.ndarray, gaps: np.ndarray, jump: np.ndarray) -> str:
    """Reason to drop one window before the kinematic check (``""``: none).

    ``v [100, 5]`` speeds in chain order, ``gaps [100, 4]`` (gap ``j`` is between chain
    cars ``j`` and ``j + 1``), ``jump [99]`` recording time gaps.
    """
    if np.any(jump):
        return "time_gap"
    if not (np.all(np.isfinite(v)) and np.all(np.isfinite(gaps))):
        return "missing_values"
    if np.any(gaps <= 0.0):
        return "negative_spacing"
    accel = np.diff(v, axis=0) / SAMPLE_DT
    if (np.any(v < 0) or np.any(v > MAX_SPEED) or np.any(np.abs(accel) > MAX_ABS_ACCEL)
            or np.any(gaps > MAX_SPACING)):
        return "outlier"
    return ""


def window_to_episode(v: np.ndarray, gaps: np.ndarray) -> np.ndarray:
    """One window as an episode ``[100, 15]`` (float64).

    ``v [100, 5]`` speeds, ``gaps [100, 4]`` (gap ``j`` between chain cars ``j`` and
    ``j + 1``). The chain leader's position is the trapezoidal integral of its speed (0 at
    t = 0), the others ``x_{j+1} = x_j - gap_j``; accelerations are central differences of
    the speeds (one-sided at the ends, ``np.gradient``).
    """
    x1 = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:, 0] + v[:-1, 0]) * SAMPLE_DT)])
    xs = np.column_stack([x1, x1[:, None] - np.cumsum(gaps, axis=1)])  # [100, 5]
    a = np.gradient(v, SAMPLE_DT, axis=0)
    return np.stack([xs, v, a], axis=-1).reshape(EPISODE_ROWS, N_COLUMNS)


def openacc_windows(table: OpenAccTable, stride: int = EPISODE_ROWS):
    """``(episodes [K, 100, 15], labels [K], FileReport, gap series from positions)``."""
    time, series, jump = resample_10hz(table)
    gaps, from_pos, unusable = adjacent_gaps(series)
    name = Path(table.path).name
    episodes, labels, found = [], [], chains(gaps)
    dropped = dict.fromkeys(DROP_REASONS, 0)
    examined = from_pos_series = 0
    for cars in found:
        v_all = np.column_stack([series["Speed", c] for c in cars])
        g_all = np.column_stack([gaps[c] for c in cars[:-1]])
        n_from_pos = sum(f"vehicles {c}-{c + 1}" in from_pos for c in cars[:-1])
        for start in range(0, len(time) - EPISODE_ROWS + 1, stride):
            rows = slice(start, start + EPISODE_ROWS)
            examined += 1
            why = window_verdict(v_all[rows], g_all[rows], jump[start:start + EPISODE_ROWS - 1])
            episode = None if why else window_to_episode(v_all[rows], g_all[rows])
            if not why and not window_kinematics_ok(episode[None])[0]:
                why = "kinematics"
            if why:
                dropped[why] += 1
                continue
            episodes.append(episode)
            labels.append(f"{name}: vehicles {cars[0]}-{cars[-1]}, t {time[start]:.1f} s")
            from_pos_series += n_from_pos
    report = FileReport(table.path, table.acc, table.distance_setting,
                        tuple(f"vehicles {c[0]}-{c[-1]}" for c in found), from_pos, unusable,
                        examined, len(episodes), dropped, rows=len(table.time),
                        truncated=table.truncated, nan_cells=table.nan_cells)
    arr = np.stack(episodes) if episodes else np.zeros((0, EPISODE_ROWS, N_COLUMNS))
    return arr, labels, report, from_pos_series


def _csv_files(path: Path, source: str) -> list[Path]:
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.suffix.lower() == ".csv")
        if not files:
            raise ValueError(f"{source}: no .csv file in the folder")
        return files
    if path.is_file():
        return [path]
    raise ValueError(f"{source}: no such file or folder")


def _no_episode_message(source: str, reports: list[FileReport]) -> str:
    parts = []
    for r in reports:
        name = Path(r.path).name
        if r.excluded:
            parts.append(f"{name}: {r.excluded}")
        elif not r.chains:
            why = "; ".join(r.unusable) or "fewer than 5 vehicles"
            parts.append(f"{name}: no 5-car chain with a gap for every pair ({why})")
        else:
            drops = ", ".join(f"{k} {v}" for k, v in r.dropped.items() if v)
            parts.append(f"{name}: all {r.windows} windows dropped ({drops})")
    return f"{source}: no episode survives: " + " | ".join(parts)


def load_openacc(path: str | Path, *, stride: int = EPISODE_ROWS, driving: str = "both"):
    """Episodes from an OpenACC CSV file or every ``*.csv`` in a folder, and the report.

    Windows of 100 samples start every ``stride`` samples in each 5-car chain; windows
    with a time gap, a missing value, a gap <= 0, an outlier (limits above) or gaps that do
    not move with their cars' speeds (the kinematic check) are dropped and counted.
    ``driving`` keeps human-driven files (``"human"``, header ``ACC,0``), ACC files
    (``"acc"``) or both. Raises ``ValueError`` for a missing path, a malformed file (named
    with the line/column; every ``.csv`` of a folder must be an OpenACC file) or when no
    episode survives (saying why, per file).
    """
    path = Path(path)
    source = f"openacc:{path}"
    if driving not in DRIVING:
        raise ValueError(f"{source}: driving: expected one of {list(DRIVING)}, got {driving!r}")
    tables = [read_openacc_csv(f) for f in _csv_files(path, source)]  # all parsed first
    all_eps, labels, reports, acc, setting, from_pos = [], [], [], [], [], 0
    for table in tables:
        if driving != "both" and table.acc != (driving == "acc"):
            reports.append(FileReport(table.path, table.acc, table.distance_setting,
                                      excluded=f"ACC {'on' if table.acc else 'off'},"
                                               f" driving: {driving}"))
            continue
        eps, lab, rep, n_pos = openacc_windows(table, stride)
        all_eps.append(eps)
        labels += lab
        reports.append(rep)
        acc += [table.acc] * len(eps)
        setting += [table.distance_setting] * len(eps)
        from_pos += n_pos
    episodes = np.concatenate(all_eps) if all_eps else np.zeros((0, EPISODE_ROWS, N_COLUMNS))
    if len(episodes) == 0:
        raise ValueError(_no_episode_message(source, reports))
    read = [r for r in reports if not r.excluded]
    dropped = {k: sum(r.dropped[k] for r in read) for k in DROP_REASONS}
    report = DataReport(
        source, tuple(r.path for r in reports),
        tuple(f"{Path(r.path).name}: {c}" for r in read for c in r.chains),
        sum(r.windows for r in read), len(episodes), dropped, tuple(reports), tuple(acc),
        tuple(setting), tuple(labels), from_pos, kinematic_stats(episodes))
    return check_episodes(episodes, source), report
