"""The sweep's ``results.csv``: its schema, an exact atomic writer and a reader.

One row per ``(variant, seed, episode)``: :data:`REQUIRED_COLUMNS` first, in order, then
any extra numeric columns. ``algo, env, variant, lam_mode`` are strings, ``seed, episode``
integers, the rest floats, written with ``repr`` so that :func:`read_csv` gives back the
same float64 bits. ``lam`` is empty on adaptive rows, ``lam_max`` on fixed ones,
``eval_return`` where no evaluation ran; an empty cell is NaN. Summaries of the table are
in :mod:`corerl_jax.outputs.stats`.
"""

from __future__ import annotations

import csv
import io
import math
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from corerl_jax.runtime import atomic
from corerl_jax.variants import LAM_MODES, Variant

REQUIRED_COLUMNS: tuple[str, ...] = (
    "algo",
    "env",
    "variant",
    "lam_mode",
    "lam",
    "lam_max",
    "seed",
    "episode",
    "episode_return",
    "prior_return",
    "improvement",
    "lam_mean",
    "eval_return",
)
STRING_COLUMNS: tuple[str, ...] = ("algo", "env", "variant", "lam_mode")
INT_COLUMNS: tuple[str, ...] = ("seed", "episode")
RESULTS_FILENAME = "results.csv"

__all__ = [
    "INT_COLUMNS",
    "LAM_MODES",
    "REQUIRED_COLUMNS",
    "RESULTS_FILENAME",
    "STRING_COLUMNS",
    "axis_columns",
    "columns_as_arrays",
    "exclude_diverged",
    "final_window",
    "format_number",
    "read_csv",
    "variant_order",
    "write_csv",
]


# --------------------------------------------------------------------------- writing


def _as_column(name: str, values: Any) -> Sequence:
    if isinstance(values, (str, bytes)):
        raise ValueError(f"column {name!r} must be a sequence of values, not a single string")
    if isinstance(values, np.ndarray):
        if values.ndim != 1:
            raise ValueError(f"column {name!r} must be 1-D, got shape {values.shape}")
        return values
    if not hasattr(values, "__len__"):
        values = list(values)
    return values


def _to_float(value: Any) -> float:
    if value is None:
        return math.nan
    if isinstance(value, str):
        # "" is the CSV spelling of NaN; anything else must parse as a number.
        return math.nan if value.strip() == "" else float(value)
    return float(value)


def _fmt_float(value: Any) -> str:
    x = _to_float(value)
    return "" if math.isnan(x) else repr(x)


def _fmt_int(name: str, row: int, value: Any) -> str:
    try:
        i = int(value)
        ok = i == value or (isinstance(value, str) and str(i) == value.strip())
    except (TypeError, ValueError):
        ok = False
    if not ok:
        raise ValueError(f"column {name!r}, row {row}: expected an integer, got {value!r}")
    return str(i)


def _check_lam_columns(columns: Mapping[str, Sequence]) -> None:
    names, modes = columns["variant"], columns["lam_mode"]
    lam, lam_max = columns["lam"], columns["lam_max"]
    seen: set[tuple] = set()  # a table has few variants: check each distinct row once
    for i, mode in enumerate(modes):
        x, xm = _to_float(lam[i]), _to_float(lam_max[i])
        key = (str(names[i]), str(mode), None if math.isnan(x) else x,
               None if math.isnan(xm) else xm)
        if key in seen:
            continue
        seen.add(key)
        v = Variant.from_row(names[i], mode, x, xm, row=i)
        if v.is_fixed and not (x >= 0 and math.isfinite(x) and math.isnan(xm)):
            raise ValueError(f"row {i}: a fixed row needs a finite lam >= 0 and an empty "
                             f"lam_max, got lam={lam[i]!r}, lam_max={lam_max[i]!r}")
        if v.is_adaptive and not (math.isnan(x) and xm >= 0 and math.isfinite(xm)):
            raise ValueError(f"row {i}: an adaptive row needs an empty lam and a finite "
                             f"lam_max >= 0, got lam={lam[i]!r}, lam_max={lam_max[i]!r}")


def write_csv(path: str | os.PathLike, columns: Mapping[str, Sequence]) -> Path:
    """Write ``columns`` (name -> equal-length sequence) to ``path`` atomically (a reader
    never sees a partial file) and return it as a ``Path``: :data:`REQUIRED_COLUMNS` first,
    then the numeric extras in order; NaN/``None`` as an empty cell.

    Raises:
      ValueError: unequal lengths or missing required columns (naming them), an unknown
        ``lam_mode``, ``lam``/``lam_max`` not set as the row's mode needs, or a
        non-integer ``seed``/``episode``.
    """
    path = Path(path)
    lines = csv_lines(columns, where=f"write_csv({path})")
    return atomic.atomic_write(path, lambda f: f.writelines(lines))


def csv_lines(columns: Mapping[str, Sequence], where: str = "csv_lines") -> list[str]:
    """The lines of :func:`write_csv`'s file, header first, each ending in ``\\n``, checked
    as it documents (errors name ``where``); a live sweep formats only its new rows."""
    cols = {str(k): _as_column(str(k), v) for k, v in columns.items()}
    missing = [c for c in REQUIRED_COLUMNS if c not in cols]
    if missing:
        raise ValueError(f"{where}: missing required column(s) {missing}")
    names = list(REQUIRED_COLUMNS) + [c for c in cols if c not in REQUIRED_COLUMNS]
    n_rows = len(cols[names[0]])
    for name in names:
        if len(cols[name]) != n_rows:
            raise ValueError(f"{where}: column {name!r} has {len(cols[name])} "
                             f"values, but column {names[0]!r} has {n_rows}")
    _check_lam_columns(cols)

    def cell(name: str, row: int) -> str:
        value = cols[name][row]
        if name in STRING_COLUMNS:
            return str(value)
        if name in INT_COLUMNS:
            return _fmt_int(name, row, value)
        try:
            return _fmt_float(value)
        except (TypeError, ValueError):
            raise ValueError(f"column {name!r}, row {row}: expected a number, "
                             f"got {value!r}") from None

    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(names)
    for row in range(n_rows):
        writer.writerow([cell(name, row) for name in names])
    return [line + "\n" for line in buf.getvalue().split("\n")[:-1]]


# --------------------------------------------------------------------------- reading


def read_csv(path: str | os.PathLike) -> dict[str, np.ndarray]:
    """The columns of a :func:`write_csv` file (or of a folder's ``results.csv``) in file
    order: :data:`STRING_COLUMNS` as ``str``, :data:`INT_COLUMNS` as ``int64``, the rest
    ``float64`` (empty -> NaN). ``FileNotFoundError`` without the file; ``ValueError``
    naming the file and line of a missing column or a malformed row."""
    path = Path(path)
    if path.is_dir():
        path = path / RESULTS_FILENAME
    if not path.is_file():
        raise FileNotFoundError(f"results file not found: {path}")
    with open(path, newline="", encoding="utf-8") as f:
        reader = csv.reader(f)
        header = next(reader, None)
        if header is None:
            raise ValueError(f"{path}: empty file (no header line)")
        header = [h.strip() for h in header]
        dupes = sorted({h for h in header if header.count(h) > 1})
        if dupes:
            raise ValueError(f"{path}: duplicate column(s) {dupes} in the header")
        missing = [c for c in REQUIRED_COLUMNS if c not in header]
        if missing:
            raise ValueError(f"{path}: missing required column(s) {missing}")
        raw: list[list[Any]] = [[] for _ in header]
        for row in reader:
            if not row:  # blank line
                continue
            line = reader.line_num
            if len(row) != len(header):
                raise ValueError(f"{path}, line {line}: expected {len(header)} fields, "
                                 f"got {len(row)}")
            for j, (name, text) in enumerate(zip(header, row, strict=True)):
                try:
                    if name in STRING_COLUMNS:
                        value: Any = text
                    elif name in INT_COLUMNS:
                        value = int(text)
                    else:
                        value = math.nan if text.strip() == "" else float(text)
                except ValueError:
                    raise ValueError(f"{path}, line {line}: column {name!r}: cannot parse "
                                     f"{text!r}") from None
                raw[j].append(value)
    out: dict[str, np.ndarray] = {}
    for name, values in zip(header, raw, strict=True):
        if name in STRING_COLUMNS:
            out[name] = np.array(values, dtype=str)
        elif name in INT_COLUMNS:
            out[name] = np.array(values, dtype=np.int64)
        else:
            out[name] = np.array(values, dtype=np.float64)
    return out


# --------------------------------------------------------------------------- summary


def final_window(n_episodes: int, final_fraction: float) -> int:
    """Trailing episodes in "the last ``final_fraction``": ``ceil(f * n)``, at least 1 (a
    tolerance keeps ``0.1 * 30`` at 3); ``ValueError`` unless ``0 < f <= 1``."""
    if not 0 < final_fraction <= 1:
        raise ValueError(f"final_fraction must be in (0, 1], got {final_fraction}")
    if n_episodes <= 0:
        return 0
    return int(min(n_episodes, max(1, math.ceil(final_fraction * n_episodes - 1e-9))))


def columns_as_arrays(cols: Mapping[str, Sequence]) -> dict[str, np.ndarray]:
    """``cols`` as numpy arrays typed like :func:`read_csv`'s (str / int64 / float64,
    ``None`` or ``""`` -> NaN); ``ValueError`` if a required column is missing."""
    missing = [c for c in REQUIRED_COLUMNS if c not in cols]
    if missing:
        raise ValueError(f"missing required column(s) {missing}")
    out: dict[str, np.ndarray] = {}
    for name, values in cols.items():
        if name in STRING_COLUMNS:
            out[name] = np.asarray(values).astype(str)
        elif name in INT_COLUMNS:
            out[name] = np.asarray(values).astype(np.int64)
        else:
            try:
                out[name] = np.asarray(values, dtype=np.float64)
            except (TypeError, ValueError):  # e.g. "" or None cells from a list
                out[name] = np.array([_to_float(v) for v in values], dtype=np.float64)
    n = {len(v) for v in out.values()}
    if len(n) > 1:
        raise ValueError(f"columns have unequal lengths {sorted(n)}")
    return out


def axis_columns(cols: Mapping[str, Any]) -> list[str]:
    """The grid-axis columns, in file order: named as their ``sweep.axes`` key,
    ``section.field``; no other column has a dot in its name."""
    return [name for name in cols if "." in name]


def _run_ids(c: Mapping[str, np.ndarray]) -> list[tuple]:
    """The run of every row: (axis values..., variant, seed)."""
    keys = [c[a] for a in axis_columns(c)] + [c["variant"], c["seed"]]
    return list(zip(*keys, strict=True))


def exclude_diverged(c: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """Drop every row of each run (axis values, variant, seed) with ``diverged == 1``
    anywhere: its NaN or huge numbers would spoil its variant's means, stds and figures."""
    if "diverged" not in c or not np.any(c["diverged"] > 0):
        return c
    ids = _run_ids(c)
    bad = {r for r, d in zip(ids, c["diverged"], strict=True) if d > 0}
    keep = np.array([r not in bad for r in ids])
    return {k: v[keep] for k, v in c.items()}


def variant_order(cols: Mapping[str, Sequence]) -> list[dict[str, Any]]:
    """``{"variant", "lam_mode", "lam", "lam_max"}`` per variant, fixed by ``lam``, then
    adaptive by ``lam_max``; ``ValueError`` if a label's rows disagree on them."""
    c = exclude_diverged(columns_as_arrays(cols))
    found: dict[str, tuple[str, float, float]] = {}
    for v, mode, lam, lam_max in zip(c["variant"], c["lam_mode"], c["lam"], c["lam_max"],
                                     strict=True):
        key = (str(mode), float(lam), float(lam_max))
        prev = found.setdefault(str(v), key)
        same = prev[0] == key[0] and all(
            (a == b) or (math.isnan(a) and math.isnan(b))
            for a, b in zip(prev[1:], key[1:], strict=True))
        if not same:
            raise ValueError(f"variant {v!r} has inconsistent rows: (lam_mode, lam, lam_max) "
                             f"{prev} and {key}")

    def sort_key(item: tuple[str, tuple[str, float, float]]) -> tuple:
        label, (mode, lam, lam_max) = item
        if Variant.from_row(label, mode, lam, lam_max).is_fixed:
            return (0, lam, label)
        return (1, lam_max if not math.isnan(lam_max) else math.inf, label)

    return [{"variant": label, "lam_mode": mode, "lam": lam, "lam_max": lam_max}
            for label, (mode, lam, lam_max) in sorted(found.items(), key=sort_key)]


def format_number(x: Any) -> str:
    """Compact display form of a number for tables and annotations (NaN -> "–")."""
    try:
        x = float(x)
    except (TypeError, ValueError):
        return str(x)
    if math.isnan(x):
        return "–"
    if math.isinf(x):
        return "∞" if x > 0 else "−∞"
    a = abs(x)
    if a == 0:
        return "0"
    if a >= 1e5 or (0 < a < 1e-3):
        return f"{x:.2e}"
    if a >= 100:
        return f"{x:.1f}"
    if a >= 1:
        return f"{x:.2f}"
    return f"{x:.3f}"


def __getattr__(name: str):
    """``atomic_write``, ``fsync_dir``: :mod:`corerl_jax.runtime.atomic`'s, deprecated here."""
    if name in atomic.__all__:
        import warnings

        warnings.warn(f"corerl_jax.outputs.results.{name} moved to corerl_jax.runtime.atomic"
                      f".{name}; import it from there (the old name goes in the next release)",
                      DeprecationWarning, stacklevel=2)
        return getattr(atomic, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
