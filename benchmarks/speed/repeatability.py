"""Do repeated runs of the suite agree? Each headline key's median across several runs.

    python benchmarks/speed/repeatability.py RUN_DIR RUN_DIR [RUN_DIR ...] [--out FILE] [--tol 0.15]

Each ``RUN_DIR`` holds a ``bench.json`` of ``python benchmarks/speed/run.py`` (the same mode, on
one machine). Per headline key: every run's median and min–max of its rounds, and the
largest median over the smallest. Ratios (ours / theirs) should agree within ``--tol``;
absolute rates (``*_per_s``) follow the machine's speed and are shown, not judged. Writes
markdown to ``--out`` (default: stdout); exits 1 when a ratio is outside the tolerance.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

if __name__ == "__main__":  # run as a file: import `benchmarks` from the repo root
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from benchmarks.speed import benchlib


def is_ratio(key: str) -> bool:
    """Whether a headline key is ours over theirs (not an absolute rate)."""
    return not key.endswith("_per_s")


def compare(benches: list[dict], tol: float) -> tuple[list[list[str]], list[str]]:
    """Table rows and the ratio keys whose medians differ by more than ``tol``."""
    rows, outside = [], []
    for key, _, what in benchlib.HEADLINE_KEYS:
        vals = [b.get(key) for b in benches]
        if any(v is None for v in vals):
            continue
        cells = []
        for b in benches:
            spread = b.get(f"{key}_spread") or [b[key], b[key]]
            n = len(b.get(f"{key}_rounds") or [])
            cells.append(f"{benchlib.shown(key, b[key])} ({benchlib.shown(key, spread[0])} –"
                         f" {benchlib.shown(key, spread[1])}, {n})")
        worst = max(vals) / min(vals) if min(vals) > 0 else float("inf")
        verdict = "–" if not is_ratio(key) else ("yes" if worst <= 1 + tol else "NO")
        if is_ratio(key) and worst > 1 + tol:
            outside.append(key)
        rows.append([f"`{key}`", what, *cells, f"{worst:.3f}", verdict])
    return rows, outside


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="+", type=Path, help="folders with a bench.json each")
    p.add_argument("--out", type=Path, default=None)
    p.add_argument("--tol", type=float, default=0.15)
    args = p.parse_args(argv)
    if len(args.runs) < 2:
        p.error("expected at least two run folders")
    benches = []
    for d in args.runs:
        f = d / "bench.json"
        if not f.is_file():
            p.error(f"{f}: no bench.json (expected the --out folder of benchmarks/speed/run.py)")
        benches.append(json.loads(f.read_text()))
    commands = {b.get("command") for b in benches}
    if len(commands) != 1:
        p.error(f"the runs used different commands: {sorted(map(str, commands))}")
    rows, outside = compare(benches, args.tol)
    loads = "; ".join(f"run {i + 1}: {b['load_average_start'][0]:.1f} → "
                      f"{b['load_average_end'][0]:.1f}, {b['seconds']['total'] / 60:.1f} min"
                      for i, b in enumerate(benches))
    text = "\n\n".join([
        f"# Repeatability of `{commands.pop()}`",
        f"{len(benches)} runs on {benches[0]['machine']}. Load average (1 min) at the start →"
        f" end, and each run's length: {loads}.",
        f"Per key and run: the median of the rounds (min – max, rounds). `max / min`: the"
        f" largest run's median over the smallest; ratios within {100 * args.tol:.0f} %:"
        " yes or NO (absolute rates follow the machine's speed and are not judged).",
        benchlib.md_table(["key", "what (ours / theirs)",
                           *[f"run {i + 1}" for i in range(len(benches))], "max / min",
                           f"within {100 * args.tol:.0f} %"], rows),
        "Every ratio within the tolerance." if not outside else
        f"Outside the tolerance: {', '.join(f'`{k}`' for k in outside)}.",
    ]) + "\n"
    if args.out:
        args.out.write_text(text)
    else:
        print(text, end="")
    return 1 if outside else 0


if __name__ == "__main__":
    sys.exit(main())
