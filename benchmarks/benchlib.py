"""Shared pieces of the benchmarks: machine info, timing, outputs, NumPy cartpole, peers.

Every benchmark module here has ``run(mode) -> dict`` (its measurements, with a markdown
table under ``"table"``), ``mode`` one of ``smoke`` (seconds: CI checks that it runs),
``quick`` and ``full``, and writes ``<name>.json`` / ``<name>.md`` when run on its own;
``benchmarks/run.py`` runs them all into ``bench.json`` / ``bench.md``.
Peer packages (gymnax, rejax, stable-baselines3, gymnasium, torch) come from the
``bench`` extra; a benchmark whose package is missing reports ``skipped`` with the reason.
"""

from __future__ import annotations

import datetime
import importlib
import importlib.metadata as md
import json
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results"
if str(ROOT) not in sys.path:  # run as `python benchmarks/x.py` from anywhere
    sys.path.insert(0, str(ROOT))

PACKAGES = ("jax", "jaxlib", "flax", "optax", "numpy", "gymnax", "rejax", "stable-baselines3",
            "gymnasium", "torch", "corerl-jax")


class Skipped(Exception):  # noqa: N818  (reads as `except Skipped`)
    """A peer benchmark cannot run here (its package is missing or fails); says why."""


def need(module: str, package: str | None = None):
    """Import ``module`` or raise :class:`Skipped` naming the ``bench`` extra."""
    try:
        return importlib.import_module(module)
    except ImportError as e:
        raise Skipped(f"{package or module} is not installed ({e}); install the bench extra:"
                      " pip install -e '.[bench]'") from None


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def machine_info() -> dict:
    import jax

    versions = {}
    for pkg in PACKAGES:
        try:
            versions[pkg] = md.version(pkg)
        except md.PackageNotFoundError:
            versions[pkg] = None
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    dev = jax.devices()[0]
    mem = None
    try:
        with open("/proc/meminfo") as f:
            mem = int(next(x for x in f if x.startswith("MemTotal:")).split()[1]) * 1024
    except (OSError, StopIteration):
        pass
    return {
        "date": datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC"),
        "cpu": cpu_model(),
        "cores": cores,
        "memory_bytes": mem,
        # other work on the machine skews absolute numbers (ratios are measured side by side)
        "load_average_1min": os.getloadavg()[0] if hasattr(os, "getloadavg") else None,
        "device": f"{dev.platform} ({dev.device_kind}) x {len(jax.devices())}",
        "python": platform.python_version(),
        "versions": versions,
    }


def machine_line(info: dict) -> str:
    v = info["versions"]
    return (f"{info['date']}; {info['cpu']}, {info['cores']} cores, device {info['device']};"
            f" load average {info['load_average_1min']:.1f} at start; jax {v['jax']},"
            f" Python {info['python']}")


def timed(fn: Callable[[], object], repeats: int) -> list[float]:
    """Wall seconds of ``repeats`` calls of ``fn`` (which must block until done)."""
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t0)
    return out


def median(xs) -> float:
    return float(statistics.median(xs))


def ratio(a: float | None, b: float | None) -> float | None:
    return None if a is None or b is None or b <= 0 else a / b


def fmt(x, digits: int = 0) -> str:
    if x is None:
        return "–"
    if isinstance(x, str):
        return x
    if digits == 0 and abs(x) >= 10:
        return f"{x:,.0f}"
    return f"{x:,.{max(digits, 2)}f}" if abs(x) < 10 else f"{x:,.{digits}f}"


def md_table(header: list[str], rows: list[list]) -> str:
    lines = ["| " + " | ".join(header) + " |",
             "|" + "|".join("---" if i == 0 else "---:" for i in range(len(header))) + "|"]
    lines += ["| " + " | ".join(fmt(c) if not isinstance(c, str) else c for c in r) + " |"
              for r in rows]
    return "\n".join(lines)


def write(out_dir: Path, name: str, result: dict, title: str) -> None:
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / f"{name}.json").write_text(json.dumps(result, indent=2, default=float) + "\n")
    text = f"# {title}\n\nMachine: {machine_line(result['machine'])}\n\n{result['table']}\n"
    (out_dir / f"{name}.md").write_text(text)


MODES = ("smoke", "quick", "full")


def add_mode_flags(p) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument("--quick", dest="mode", action="store_const", const="quick",
                   help="shorter measurements")
    g.add_argument("--smoke", dest="mode", action="store_const", const="smoke",
                   help="tiny sizes, seconds: checks that everything runs (CI)")
    p.set_defaults(mode="full")


def main_for(name: str, title: str, run: Callable[[str], dict], argv=None) -> int:
    """The ``__main__`` of a benchmark module: ``[--quick | --smoke] [--out DIR]``."""
    import argparse

    p = argparse.ArgumentParser(description=title)
    add_mode_flags(p)
    p.add_argument("--out", type=Path, default=RESULTS)
    args = p.parse_args(argv)
    result = {"machine": machine_info(), "mode": args.mode, **run(args.mode)}
    write(args.out, name, result, title)
    print(result["table"])
    return 0


# --- the paper's cartpole in NumPy (for the NumPy loop, the Python-loop DDPG, SB3) ----------
class NumpyCartPole:
    """``envs_jax.cartpole`` in NumPy, one environment: same Euler step, reward, start."""

    def __init__(self, seed: int = 0, gravity=9.8, masscart=1.0, masspole=0.1, length=0.5,
                 force_mag=10.0, tau=0.02, episode_steps=100):
        self.g, self.mc, self.mp, self.l = gravity, masscart, masspole, length
        self.force_mag, self.tau, self.episode_steps = force_mag, tau, episode_steps
        self.rng = np.random.default_rng(seed)
        self.x = np.zeros(4, np.float32)
        self.t = 0

    def reset(self) -> np.ndarray:
        low = np.array([-0.01, -0.01, -0.5, -0.01], np.float32)
        self.x = self.rng.uniform(low, -low).astype(np.float32)
        self.t = 0
        return self.x.copy()

    def dynamics(self, x: np.ndarray, u: float) -> np.ndarray:
        force = min(max(float(u), -self.force_mag), self.force_mag)
        _, x_dot, theta, theta_dot = x
        total = self.mp + self.mc
        pml = self.mp * self.l
        sin_t, cos_t = np.sin(theta), np.cos(theta)
        temp = (force + pml * theta_dot**2 * sin_t) / total
        theta_acc = (self.g * sin_t - cos_t * temp) / (
            self.l * (4.0 / 3.0 - self.mp * cos_t**2 / total))
        x_acc = temp - pml * theta_acc * cos_t / total
        return (x + self.tau * np.array([x_dot, x_acc, theta_dot, theta_acc])).astype(np.float32)

    def step(self, u: float) -> tuple[np.ndarray, float, bool]:
        """``(next state, reward, truncated)``; the episode ends after 100 steps."""
        self.x = self.dynamics(self.x, u)
        self.t += 1
        r = -100.0 * abs(float(self.x[2])) - 2.0 * float(self.x[0]) ** 2
        return self.x.copy(), r, self.t >= self.episode_steps


def prior_gain() -> tuple[np.ndarray, float]:
    """The default (H-infinity) cartpole prior as NumPy ``(K [1, 4], u_max)``."""
    from corerl_jax.priors.cartpole import cartpole_prior

    p = cartpole_prior("hinf")
    return np.asarray(p.K, np.float64), float(np.asarray(p.u_max).reshape(-1)[0])
