"""What the speed measurements share: machine info, timing, outputs, NumPy cartpole, peers.

Every benchmark module here has ``run(mode) -> dict`` (its measurements, with a markdown
table under ``"table"``), ``mode`` one of ``smoke`` (seconds: CI checks that it runs),
``quick`` and ``full``, and writes ``<name>.json`` / ``<name>.md`` when run on its own;
``benchmarks/speed/run.py`` runs them all into ``bench.json`` / ``bench.md``.
Peer packages (gymnax, rejax, stable-baselines3, gymnasium, torch) come from the
``bench`` extra; a benchmark whose package is missing reports ``skipped`` with the reason.
"""

from __future__ import annotations

import datetime
import importlib
import importlib.metadata as md
import importlib.util
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np

from benchmarks.common import RESULTS, ROOT

PACKAGES = ("jax", "jaxlib", "flax", "optax", "numpy", "gymnax", "rejax", "stable-baselines3",
            "gymnasium", "torch", "corerl-jax")


class Skipped(Exception):  # noqa: N818  (reads as `except Skipped`)
    """A peer benchmark cannot run here (its package is missing or fails); says why."""


BENCH_EXTRA = "install the bench extra: pip install -e '.[bench]'"


def need(module: str, package: str | None = None, hint: str = BENCH_EXTRA):
    """Import ``module`` or raise :class:`Skipped` saying how to install it (``hint``)."""
    try:
        return importlib.import_module(module)
    except ImportError as e:
        raise Skipped(f"{package or module} is not installed ({e}); {hint}") from None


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


HEADLINE_KEYS = (  # (key, section, what: ours / theirs), in bench.json and bench.md
    ("speedup_vs_sequential", "sweep", "DDPG grid vs the same learner one run at a time per"
     " core"),
    ("speedup_vs_python_loop", "sweep", "DDPG grid vs a per-step Python loop (original's style),"
     " one per core"),
    ("speedup_vs_sb3", "sweep", "DDPG grid vs Stable-Baselines3 DDPG (torch CPU), one run per"
     " core"),
    ("speedup_vs_rejax_td3", "same", "TD3 grid vs rejax TD3, the same runs vmapped"),
    ("speedup_vs_rejax_td3_updates", "same", "TD3 grid with the delay on each run's updates"
     " (`delay_clock: updates`) vs rejax TD3, the same runs vmapped"),
    ("speedup_vs_rejax_sac", "same", "SAC grid vs rejax SAC, the same runs vmapped"),
    ("speedup_vs_sbx_td3", "same", "TD3 grid vs SBX TD3 (JAX), one run per core"),
    ("speedup_ddpg_vs_rejax_td3", "sweep", "DDPG grid vs rejax TD3 (policy delay 1; not the"
     " same algorithm), the same runs vmapped"),
    ("fraction_of_limit", "sweep", "DDPG grid env steps/s over its bare vmapped update, both"
     " sampling from full buffers"),
    ("bare_update_limit_steps_per_s", "sweep", "the bare vmapped DDPG update, agent-updates/s"),
    ("speedup_vs_rejax_ppo", "sweep", "PPO grid vs rejax PPO, same number of seeds vmapped"),
    ("speedup_vs_sequential_ppo", "sweep", "PPO grid vs the same learner one run at a time per"
     " core"),
    ("env_speedup_vs_gymnax_b1024", "env", "cartpole steps/s vs gymnax CartPole-v1, batch 1024"),
    ("env_speedup_vs_gymnax_b1", "env", "cartpole steps/s vs gymnax CartPole-v1, batch 1"),
    ("env_speedup_vs_numpy", "env", "cartpole steps/s (batch 1024 per core) vs a NumPy loop per"
     " core"),
    ("flop_utilization", "flops", "DDPG 64-64 update FLOP/s over the matmul peak"),
    ("flop_utilization_paper", "flops", "DDPG 400-300 update FLOP/s over the matmul peak"),
    ("warm_speedup", "compile", "compile seconds of the five CPU configs, cold over warm"
     " (caches filled)"),
)


def shown(key: str, v) -> str:
    """A headline value as the tables show it (a percentage, a rate or a ratio)."""
    if v is None:
        return "–"
    if key.startswith(("flop", "fraction")):
        return f"{100 * v:.1f} %"
    if key.endswith("_per_s"):
        return f"{v:,.0f}"
    return f"{v:,.2f}x" if v < 10 else f"{v:,.1f}x"


# --- rounds: ours and a peer alternated, the median of per-round ratios ---------------------
def rate(fn: Callable[[], object], work: float) -> Callable[[], float]:
    """A side for :func:`alternate_pairs`: ``work`` units over the wall seconds of one ``fn()``
    (which must block until done)."""
    def side() -> float:
        t0 = time.perf_counter()
        fn()
        return work / (time.perf_counter() - t0)
    return side


def alternate_pairs(sides: dict[str, Callable[[], float]], pairs: list[tuple[str, ...]],
                    rounds: int, warmup: int = 1, best_of: int = 1,
                    best_of_pair: dict[str, int] | None = None
                    ) -> tuple[dict[str, list[float]], dict[str, list[float]]]:
    """``(rates, ratios)``: per round, each pair's two sides timed back to back (the pair
    order and the order within each pair reversed every other round), after ``warmup``
    untimed rounds. With ``best_of = k`` the pair's sides take turns k times (a b a b) and
    each side's rate is the best of its k calls (``best_of_pair["a/b"]`` sets a pair's own
    k: a cheap pair can take more turns than the round's costly ones). ``ratios["a/b"]``
    holds the per-round ``rate_a / rate_b``; ``rates[side]`` its per-round rate (the mean
    over the pairs it is in). A one-side "pair" ``(a,)`` is timed in its turn and gives a
    rate only (a peer that is not installed).

    A round of eight sides lasts long enough for the machine's speed to move within it
    (measured: every side 1.6x faster from the first round to the last); two calls a
    second apart share the speed, so their ratio does not drift with it. A single call
    of a second is still often slowed by 20-30 % by something else on the machine (an
    idle 2-core VM); the best of two drops most of those.
    """
    missing = {n for pair in pairs for n in pair} - set(sides)
    if missing:
        raise KeyError(f"alternate_pairs: no side named {sorted(missing)}")
    if any(len(p) not in (1, 2) for p in pairs):
        raise ValueError(f"alternate_pairs: pairs of one or two sides, got {pairs}")
    ratios: dict[str, list[float]] = {"/".join(p): [] for p in pairs if len(p) == 2}
    rates: dict[str, list[float]] = {n: [] for n in dict.fromkeys(n for p in pairs for n in p)}
    for r in range(warmup + rounds):
        seen: dict[str, list[float]] = {n: [] for n in rates}
        for pair in pairs if r % 2 == 0 else pairs[::-1]:
            order = pair if r % 2 == 0 else pair[::-1]
            got = dict.fromkeys(order, 0.0)
            for _ in range((best_of_pair or {}).get("/".join(pair), best_of)):
                for n in order:
                    got[n] = max(got[n], float(sides[n]()))
            if r >= warmup:
                if len(pair) == 2:
                    ratios["/".join(pair)].append(got[pair[0]] / got[pair[1]])
                for n, v in got.items():
                    seen[n].append(v)
        if r >= warmup:
            for n, vs in seen.items():
                rates[n].append(float(sum(vs) / len(vs)))
    return rates, ratios


class Worker:
    """A peer in a process of its own (torch next to XLA's threads would skew both), a side
    for :func:`alternate_pairs`: each call asks it to time one measurement and returns the rate.

    ``args`` start ``python`` (default: this interpreter) on a script that sets the peer
    up (its warm-up included), prints ``@@ready``, then answers every ``go`` line on stdin
    with ``@@<rate>`` and exits on ``quit``; between requests it waits on stdin and takes
    no CPU. With ``cpu`` the process (every thread it starts) runs on that core only.
    """

    def __init__(self, args: list[str], cpu: int | None = None, python: str | None = None):
        self.err = tempfile.TemporaryFile(mode="w+")  # noqa: SIM115 (closed in close())
        self.proc = subprocess.Popen([python or sys.executable, *args], cwd=ROOT, text=True,
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                     stderr=self.err)
        if cpu is not None:
            # Pinned from here, not in a preexec_fn (a fork of this multithreaded process
            # that runs Python can deadlock): the child is still starting its interpreter,
            # and every thread it starts later inherits the mask.
            os.sched_setaffinity(self.proc.pid, {cpu})
        self._answer()  # @@ready

    def _answer(self) -> str:
        for line in self.proc.stdout:
            if line.startswith("@@"):
                return line[2:].strip()
        self.err.seek(0)
        raise RuntimeError(f"peer process exited: {self.err.read()[-800:]}")

    def go(self) -> None:
        self.proc.stdin.write("go\n")
        self.proc.stdin.flush()

    def __call__(self) -> float:
        self.go()
        return float(self._answer())

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.stdin.write("quit\n")
            self.proc.stdin.flush()
            self.proc.wait(timeout=60)
        self.err.close()


PEER_PYTHON = "CORERL_JAX_PEER_PYTHON"  # the interpreter of a peer that needs its own venv


def peer_python() -> str:
    """The interpreter that runs a one-run peer with packages of its own (SBX: torch and
    stable-baselines3 beside jax): ``$CORERL_JAX_PEER_PYTHON`` (``--peer-python``), else
    this one."""
    return os.environ.get(PEER_PYTHON) or sys.executable


def has_module(python: str, module: str) -> bool:
    """Whether ``python`` can import ``module`` (found, not imported: no side effects)."""
    if python == sys.executable:
        return importlib.util.find_spec(module) is not None
    code = f"import importlib.util, sys; sys.exit(importlib.util.find_spec({module!r}) is None)"
    try:
        return subprocess.run([python, "-c", code], capture_output=True, timeout=120,
                              check=False).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        return False


def versions_in(python: str, packages: tuple[str, ...]) -> dict:
    """``{package: version or None}`` as ``python`` has them installed."""
    code = ("import importlib.metadata as m, json, sys\n"
            "def v(p):\n    try: return m.version(p)\n"
            "    except m.PackageNotFoundError: return None\n"
            "print(json.dumps({p: v(p) for p in sys.argv[1:]}))")
    r = subprocess.run([python, "-c", code, *packages], capture_output=True, text=True,
                       timeout=120, check=False)
    return json.loads(r.stdout) if r.returncode == 0 else dict.fromkeys(packages)


def cores() -> list[int]:
    """The cores this process may run on."""
    return sorted(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else [None]


class WorkerGroup:
    """A one-run peer on every core at once: one :class:`Worker` per core (each pinned to
    its core), all asked at once; a call returns their summed ``work`` over the wall
    seconds until the last has answered.

    What a user with this machine does with a tool that runs one run per process: start
    one per core. Timed so, the peer has the cores our grid has, and a core that the
    machine slows for a while slows both sides of the ratio (measured: one-core peers
    against our all-core grid moved by 21-34 % between three runs of the same code).
    """

    def __init__(self, args: list[str], work: float, python: str | None = None):
        self.work = work
        self.workers: list[Worker] = []
        try:
            for cpu in cores():
                self.workers.append(Worker(args, cpu, python))
        except BaseException:
            self.close()
            raise

    def __call__(self) -> float:
        t0 = time.perf_counter()
        for w in self.workers:
            w.go()
        for w in self.workers:
            w._answer()
        return len(self.workers) * self.work / (time.perf_counter() - t0)

    def close(self) -> None:
        for w in self.workers:
            w.close()


def serve(measure: Callable[[], float]) -> None:
    """The worker side of :class:`Worker`: ``@@ready``, then one ``measure()`` per ``go``."""
    print("@@ready", flush=True)
    for line in sys.stdin:
        if line.strip() != "go":
            break
        print(f"@@{measure()!r}", flush=True)


def matmul_peak_side(n: int):
    """``(side, info)``: float32 ``jnp.dot`` of two ``n x n`` matrices, the better of one
    device alone and all devices at once, best of 3 calls each; the side returns FLOP/s
    (a peak, so that a FLOP utilisation can be timed in the same rounds as the update)."""
    import jax
    import jax.numpy as jnp

    devs = jax.devices()
    xs = [jax.device_put(jnp.ones((n, n), jnp.float32), d) for d in devs]
    f = jax.jit(lambda a: a @ a)
    for x in xs:
        jax.block_until_ready(f(x))
    flops = 2 * n**3

    def side() -> float:
        one = min(timed(lambda: jax.block_until_ready(f(xs[0])), 3))
        every = min(timed(lambda: jax.block_until_ready([f(x) for x in xs]), 3))
        return max(flops / one, len(devs) * flops / every)

    return side, {"n": n, "devices": len(devs)}


def put_rounds(res: dict, key: str, values: list[float] | None) -> None:
    """``res[key]`` = the median of ``values``, ``key_rounds`` = them and ``key_spread`` =
    ``[min, max]`` (all None when there are none: a skipped peer)."""
    res[key] = median(values) if values else None
    res[f"{key}_rounds"] = list(values) if values else None
    res[f"{key}_spread"] = [min(values), max(values)] if values else None


def fmt_rounds(res: dict, key: str, digits: int = 2, percent: bool = False) -> str:
    """``"median (min-max)"`` of :func:`put_rounds`' three keys, for a table cell."""
    v, spread = res.get(key), res.get(f"{key}_spread")
    if v is None:
        return "–"
    f = (lambda x: f"{100 * x:.1f}") if percent else (lambda x: fmt(x, digits))
    unit = " %" if percent else ""
    return f"{f(v)}{unit} ({f(spread[0])}–{f(spread[1])})"


def rounds_stats(values: list[float]) -> dict:
    """Median and ``[min, max]`` of a side's per-round rates."""
    return {"median": median(values), "spread": [min(values), max(values)], "rounds": values}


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
    p.add_argument("--peer-python", metavar="PATH",
                   help="the interpreter of the peers that need packages of their own (SBX:"
                   f" sbx-rl, torch, stable-baselines3); default ${PEER_PYTHON}, else this one")


def use_flags(args) -> None:
    """What :func:`add_mode_flags` set beside the mode: ``--peer-python`` into the
    environment, where :func:`peer_python` (and every process started after) reads it."""
    if getattr(args, "peer_python", None):
        os.environ[PEER_PYTHON] = args.peer_python


def main_for(name: str, title: str, run: Callable[[str], dict], argv=None) -> int:
    """The ``__main__`` of a benchmark module: ``[--quick | --smoke] [--out DIR]``."""
    import argparse

    p = argparse.ArgumentParser(description=title)
    add_mode_flags(p)
    p.add_argument("--out", type=Path, default=RESULTS)
    args = p.parse_args(argv)
    use_flags(args)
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
