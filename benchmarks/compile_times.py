"""Compile seconds of the chunk program per CPU config, cold and warm (persistent cache).

    python benchmarks/compile_times.py [--quick | --smoke] [--out benchmarks/results]

For each CPU config, the sweep runs in fresh processes with one chunk of episodes
(``--episodes <chunk_episodes>``, the config's whole grid): first with an empty
compilation cache (cold: what every run paid before the cache), then with the cache the
first run filled (warm: what a second run of the same config pays; the faster of
``WARM_RUNS`` warm runs). ``compile_seconds`` is the sweep's own figure from
``meta.json`` (lowering + XLA compile + the init program); ``setup_seconds`` is what
comes before it (env, prior synthesis, the learner's probe
states, plan), reported beside it because a user waits for both.
The machine's load average is recorded with each pair: compile time is one core's work,
and a busy machine stretches it. The full mode measures every config three times, taking
the configs in turn (one pass over all of them, then the next), and reports the median
and the range: on a shared 2-core machine one run's speed drifts by 20-40 %, so a single
pair says little about a 10 % change. ``--quick`` measures once; ``--smoke`` runs the tiny
test config only.

Beside each pair, the machine's speed: the compile seconds of a fixed reference program
(:func:`reference_seconds`, about 150 XLA kernels, independent of this project's code),
and each config's cold seconds in units of it. The same machine's compile speed has been
seen to change by up to 5x within an hour; the ratio roughly tells a change of the code
from a change of the machine between two tables (it moved by up to 25 % between phases).
"""

from __future__ import annotations

import itertools
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import benchlib

CONFIGS = ("cartpole_ddpg_cpu", "car_following_ddpg_cpu", "racecar_ddpg_cpu",
           "cartpole_ppo_cpu", "cartpole_trpo_cpu")


def _one_run(config: Path, out: Path, cache: Path, episodes: int | None) -> dict:
    env = {k: v for k, v in os.environ.items()
           if k not in ("JAX_COMPILATION_CACHE_DIR", "CORERL_JAX_NO_COMPILE_CACHE")}
    env["CORERL_JAX_CACHE_DIR"] = str(cache)
    cmd = [sys.executable, "-m", "corerl_jax.sweep", str(config), "--out", str(out),
           "--no-progress", "--no-figures"]
    if episodes is not None:
        cmd += ["--episodes", str(episodes)]
    res = subprocess.run(cmd, cwd=benchlib.ROOT, env=env, capture_output=True, text=True,
                         timeout=1800, check=False)
    if res.returncode != 0:
        raise RuntimeError(f"{config.name}: the sweep failed:\n{res.stderr[-2000:]}")
    return json.loads((out / "meta.json").read_text())


def _reference_program(x, w):
    """48 dense layers with element-wise work and a row reduction between them, in a
    100-step scan: XLA:CPU compiles it to about 150 kernels."""
    import jax
    import jax.numpy as jnp

    def step(c, i):
        h = c
        for k in range(48):
            h = (jnp.tanh(h @ w[k % 4]) * (1.0 + 0.01 * k)
                 + jnp.sin(h) * jnp.sum(h, axis=1, keepdims=True) * 1e-3)
        return c + 0.01 * h, jnp.max(h)

    return jax.lax.scan(step, x, jnp.arange(100.0))


_REFERENCE_COMPILES = itertools.count()


def reference_seconds(repeats: int = 3) -> float:
    """Median XLA compile seconds of :func:`_reference_program` (0.76-4.2 s on one idle
    2-core AMD EPYC within two hours): how fast this machine compiles right now. Every
    compile differs in an inert compile option, so no cache serves it (jax keeps compiled
    programs in memory)."""
    import time

    import jax
    import jax.numpy as jnp

    lowered = jax.jit(_reference_program).lower(jnp.ones((8, 64)), jnp.ones((4, 64, 64)))
    seconds = []
    for _ in range(repeats):
        inert = {"xla_cpu_collective_timeout_seconds": 3000 + next(_REFERENCE_COMPILES)}
        t0 = time.perf_counter()
        lowered.compile(compiler_options=inert)
        seconds.append(time.perf_counter() - t0)
    return statistics.median(seconds)


def measure(config: Path, one_chunk: bool = True, warm_runs: int = 1) -> dict:
    """``{cold_s, warm_s, ratio, setup_cold_s, setup_warm_s, load_1min, reference_s}`` of
    one config (fresh processes: a cold one, then ``warm_runs`` warm ones, the fastest
    counted; the reference program's compile seconds just before)."""
    import yaml

    chunk = yaml.safe_load(config.read_text())["sweep"]["chunk_episodes"] if one_chunk else None
    load = os.getloadavg()[0]
    reference = reference_seconds()
    with tempfile.TemporaryDirectory(prefix="corerl-compile-bench-") as tmp:
        tmp = Path(tmp)
        cold = _one_run(config, tmp / "cold", tmp / "cache", chunk)
        warms = [_one_run(config, tmp / f"warm{i}", tmp / "cache", chunk)
                 for i in range(warm_runs)]
    warm = min(warms, key=lambda m: m["compile_seconds"])
    return {"cold_s": cold["compile_seconds"], "warm_s": warm["compile_seconds"],
            "ratio": cold["compile_seconds"] / max(warm["compile_seconds"], 1e-9),
            "setup_cold_s": cold["setup_seconds"], "setup_warm_s": warm["setup_seconds"],
            "load_1min": load, "reference_s": reference}


REPEATS = {"full": 3, "quick": 1, "smoke": 1}
# Warm starts per cold one, the fastest counted: a warm start is about a second, and one
# slowed call moved the worst config's cold / warm by 20 % between two quick runs.
WARM_RUNS = {"full": 2, "quick": 2, "smoke": 1}


def run(mode: str) -> dict:
    """Cold and warm compile seconds per config (median of ``REPEATS[mode]`` pairs);
    ``smoke``: the tiny test config only."""
    if mode == "smoke":
        configs = {"tiny (tests)": benchlib.ROOT / "tests" / "configs" / "tiny.yaml"}
    else:
        configs = {name: benchlib.ROOT / "configs" / f"{name}.yaml" for name in CONFIGS}
    runs = {name: [] for name in configs}
    for r in range(REPEATS[mode]):
        for name, path in configs.items():
            print(f"  compile: {name} ({r + 1} of {REPEATS[mode]})", flush=True)
            runs[name].append(measure(path, warm_runs=WARM_RUNS[mode]))
    rows, per = [], {}
    for name, ms in runs.items():
        cold, warm = [m["cold_s"] for m in ms], [m["warm_s"] for m in ms]
        loads = [m["load_1min"] for m in ms]
        m = {"cold_s": statistics.median(cold), "warm_s": statistics.median(warm),
             "cold_runs": cold, "warm_runs": warm, "load_1min": max(loads),
             "setup_cold_s": statistics.median(x["setup_cold_s"] for x in ms),
             "setup_warm_s": statistics.median(x["setup_warm_s"] for x in ms),
             "reference_runs": [x["reference_s"] for x in ms],
             "cold_over_reference": statistics.median(x["cold_s"] / x["reference_s"]
                                                      for x in ms)}
        m["ratio"] = m["cold_s"] / max(m["warm_s"], 1e-9)
        per[name] = m
        rows.append([f"`{name}`", f"{m['cold_s']:.1f}", _span(cold, 1), f"{m['warm_s']:.2f}",
                     f"{m['ratio']:.1f}x", f"{m['setup_cold_s']:.1f} / {m['setup_warm_s']:.1f}",
                     _span(m["reference_runs"], 2), f"{m['cold_over_reference']:.1f}",
                     _span(loads, 1)])
    table = benchlib.md_table(
        ["config", "cold compile, median (s)", "cold, range", "warm, cached (s)",
         "cold / warm", "set-up before it, cold / warm (s)", "reference program (s)",
         "cold / reference", "load (1 min)"], rows)
    res = {"configs": per, "table": table, "repeats": REPEATS[mode]}
    # per repeat, the worst config's cold / warm (cold and warm are timed back to back)
    benchlib.put_rounds(res, "min_warm_speedup", [
        min(ms[r]["cold_s"] / max(ms[r]["warm_s"], 1e-9) for ms in runs.values())
        for r in range(REPEATS[mode])])
    res["min_warm_speedup_of_medians"] = min(m["ratio"] for m in per.values())
    return res


def _span(values, digits: int) -> str:
    lo, hi = min(values), max(values)
    return f"{lo:.{digits}f}" if lo == hi else f"{lo:.{digits}f}-{hi:.{digits}f}"


if __name__ == "__main__":
    sys.exit(benchlib.main_for("compile_times",
                               "Compile seconds per CPU config, cold and warm", run))
