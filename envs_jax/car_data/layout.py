"""The episode layout every car-following data source produces, and its report.

Episodes are ``(N, 100, 15)`` float32 arrays (the original's ``car_dat``, CORE-RL
``car/ddpg/car_dat.py``): episode ``n``, sample ``t`` (10 Hz, 100 samples = 10 s), then five
cars in chain order (car 1 leads) with three numbers each::

    [x1, v1, a1, x2, v2, a2, x3, v3, a3, x4, v4, a4, x5, v5, a5]

``x`` position along the road (m), ``v`` speed (m/s), ``a`` acceleration (m/s^2).
Vehicles are points: the headway ``x_{c-1} - x_c`` is the bumper-to-bumper gap between car
``c - 1`` and the car ``c`` behind it.
"""

from __future__ import annotations

import dataclasses
import os

EPISODE_ROWS = 100  # samples per episode (10 s at 10 Hz)
N_CARS = 5
N_COLUMNS = 3 * N_CARS
SAMPLE_DT = 0.1  # s
CONTROLLED_CAR = 4  # the learner drives car 4 (1-based)
_QUANTITY = {"x": 0, "v": 1, "a": 2}


def column(car: int, quantity: str) -> int:
    """Column of ``quantity`` ("x", "v" or "a") of ``car`` (1..5) in the 15-number row."""
    if not 1 <= car <= N_CARS or quantity not in _QUANTITY:
        raise ValueError(f"column: car must be 1..{N_CARS} and quantity one of x, v, a")
    return 3 * (car - 1) + _QUANTITY[quantity]


POSITION_COLUMNS = tuple(column(c, "x") for c in range(1, N_CARS + 1))
SPEED_COLUMNS = tuple(column(c, "v") for c in range(1, N_CARS + 1))
ACCEL_COLUMNS = tuple(column(c, "a") for c in range(1, N_CARS + 1))


@dataclasses.dataclass(frozen=True)
class FileReport:
    """What one recorded file gave, and why the rest of it was not used.

    Attributes:
      path: the file.
      acc: True when the followers drove with ACC on (the file's ``ACC`` header).
      distance_setting: the ACC distance setting (``""`` for human driving).
      chains: the 5-car chains cut from it, e.g. ``("vehicles 2-6", ...)``.
      gaps_from_positions: adjacent pairs whose gap came from E/N positions (no IVS column).
      unusable: why a vehicle or pair could not be in a chain, e.g. ``"vehicle 9: no columns"``.
      windows: candidate (chain, window) pairs examined.
      kept: episodes kept from this file.
      dropped: reason -> windows dropped for it (first reason in ``DROP_REASONS`` order).
      excluded: why the whole file was left out (``""`` when it was read).
      rows: table rows read.
      truncated: ``""``, or which last row was cut mid-row (and left out).
      nan_cells: cells written as ``NaN`` text, read as missing values.
    """

    path: str
    acc: bool = False
    distance_setting: str = ""
    chains: tuple[str, ...] = ()
    gaps_from_positions: tuple[str, ...] = ()
    unusable: tuple[str, ...] = ()
    windows: int = 0
    kept: int = 0
    dropped: dict = dataclasses.field(default_factory=dict)
    excluded: str = ""
    rows: int = 0
    truncated: str = ""
    nan_cells: int = 0

    def summary(self) -> str:
        """One line: ``name: kept 8 of 12 windows (time_gap 2, ...); ...``."""
        name = os.path.basename(self.path)
        if self.excluded:
            return f"{name}: left out ({self.excluded})"
        why = ", ".join(f"{k} {v}" for k, v in self.dropped.items() if v) or "none dropped"
        line = (f"{name}: {self.rows} rows, kept {self.kept} of {self.windows} windows"
                f" ({why}); chains {', '.join(self.chains) or 'none'}")
        if self.gaps_from_positions:
            line += f"; gaps from E/N positions: {', '.join(self.gaps_from_positions)}"
        if self.unusable:
            line += f"; unusable: {'; '.join(self.unusable)}"
        if self.nan_cells:
            line += f"; {self.nan_cells} NaN cells read as missing"
        if self.truncated:
            line += f"; TRUNCATED last row, {self.truncated}"
        return line


@dataclasses.dataclass(frozen=True)
class DataReport:
    """What a source produced: how many 10 s windows were examined, kept and dropped.

    Attributes:
      source: the data string (``"generated"``, ``"openacc:PATH"``, ``"mat:PATH"``).
      files: files read (empty for the generator).
      chains: the 5-car chains used, e.g. ``("handling_part22.csv: vehicles 2-6", ...)``.
      windows: candidate (chain, window) pairs examined.
      kept: episodes in the returned array.
      dropped: reason -> number of windows dropped for it (each window counted once, for
        the first reason in the source's drop-reason order).
      file_reports: one :class:`FileReport` per file found (recorded sources only).
      episode_acc: per returned episode, True when it was driven with ACC on.
      episode_distance_setting: per returned episode, the ACC distance setting.
      episode_labels: per returned episode, where it came from (file, vehicles, rows).
      gap_series_from_positions: of the ``4 * kept`` gap series of the returned episodes,
        how many came from E/N positions instead of an IVS column.
      kinematics: the pooled check of the returned episodes (``checks.kinematic_stats``):
        ``{"corr": ..., "rms": ...}`` of d(gap)/dt against the speed difference.
    """

    source: str
    files: tuple[str, ...] = ()
    chains: tuple[str, ...] = ()
    windows: int = 0
    kept: int = 0
    dropped: dict = dataclasses.field(default_factory=dict)
    file_reports: tuple[FileReport, ...] = ()
    episode_acc: tuple[bool, ...] = ()
    episode_distance_setting: tuple[str, ...] = ()
    episode_labels: tuple[str, ...] = ()
    gap_series_from_positions: int = 0
    kinematics: dict = dataclasses.field(default_factory=dict)

    def summary(self) -> str:
        """One line for logs: ``openacc:...: kept 120 of 150 windows (time_gap 10, ...)``."""
        why = ", ".join(f"{k} {v}" for k, v in self.dropped.items() if v) or "none dropped"
        line = f"{self.source}: kept {self.kept} of {self.windows} windows ({why})"
        if self.gap_series_from_positions:
            line += f"; {self.gap_series_from_positions} gap series from E/N positions"
        cut = [r for r in self.file_reports if r.truncated]
        if cut:
            line += f"; {len(cut)} file(s) with a truncated last row"
        return line

    def lines(self) -> list[str]:
        """The report for a terminal: :meth:`summary`, then one line per file."""
        return [f"data: {self.summary()}", *(f"  {r.summary()}" for r in self.file_reports)]

    def as_dict(self) -> dict:
        """The report as a plain dict (``dataclasses.asdict``), e.g. for JSON."""
        return dataclasses.asdict(self)
