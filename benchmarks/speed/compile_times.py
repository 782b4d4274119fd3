"""Compile seconds of the chunk program per CPU config, cold and warm (persistent cache).

    python benchmarks/speed/compile_times.py [--quick | --smoke] [--out benchmarks/results]

For each CPU config, fresh processes set the sweep up and compile it, and run nothing
(:func:`corerl_jax.sweep.runner.compile_only`, the code and the seconds of a sweep's own
``setup_seconds`` and ``compile_seconds``): first with an empty compilation cache (cold:
what every run paid before the cache), then with the cache the first one filled (warm:
what a second run of the same config pays; the faster of ``WARM_RUNS`` warm starts).
``compile_seconds`` is lowering + XLA compile + the init program; ``setup_seconds`` is
what comes before it (env, prior synthesis, the learner's probe states, plan), reported
beside it because a user waits for both.

Every config is measured ``REPEATS`` times (2 in ``--quick``), the configs taken in turn
(one round over all of them, then the next), so that each config's rounds are minutes
apart. A round's cold / warm is one cold start over the warm starts right after it; each
config reports the median of its rounds and their range. ``warm_speedup``, the headline, is
per round all the configs' cold seconds over their warm seconds (what compiling every
config costs cold, over what it costs warm), the median over the rounds: one config's
cold compile moves by up to 30 % between two rounds minutes apart, so the worst config's
ratio (``worst_config_warm_speedup``, also reported), a minimum of five such values,
moves far more than their sum. ``--smoke`` runs the tiny test config once.

Beside each pair, the machine's speed: the compile seconds of a fixed reference program
(:func:`reference_seconds`, about 150 XLA kernels, independent of this project's code),
and each config's cold seconds in units of it. The same machine's compile speed has been
seen to change by up to 5x within an hour, while a warm start (mostly Python) moves
less: cold / warm follows the compile speed, and cold / reference tells a change of the
code from a change of the machine between two tables.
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

if __name__ == "__main__":  # run as a file: import `benchmarks` from the repo root
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from benchmarks import common
from benchmarks.speed import benchlib

CONFIGS = ("cartpole_ddpg_cpu", "car_following_ddpg_cpu", "racecar_ddpg_cpu",
           "cartpole_ppo_cpu", "cartpole_trpo_cpu")


# One fresh process: host devices as the sweep sets them, then set up and compile.
_COMPILE_ONLY = """
import dataclasses, json, sys
from corerl_jax.cli import prepare_process
prepare_process([])
from corerl_jax import config
from corerl_jax.sweep.runner import compile_only
cost = compile_only(config.load(sys.argv[1]), log=lambda *_: None)
print(json.dumps(dataclasses.asdict(cost)))
"""


def _one_run(config: Path, cache: Path) -> dict:
    """``{setup_seconds, compile_seconds, programs}`` of ``config`` set up and compiled in a
    fresh process with the persistent caches in ``cache``."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("JAX_COMPILATION_CACHE_DIR", "CORERL_JAX_NO_COMPILE_CACHE")}
    env["CORERL_JAX_CACHE_DIR"] = str(cache)
    res = subprocess.run([sys.executable, "-c", _COMPILE_ONLY, str(config)],
                         cwd=common.ROOT, env=env, capture_output=True, text=True,
                         timeout=1800, check=False)
    if res.returncode != 0:
        raise RuntimeError(f"{config.name}: set-up and compile failed:\n{res.stderr[-2000:]}")
    return json.loads(res.stdout.strip().splitlines()[-1])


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


def measure(config: Path, warm_runs: int = 1) -> dict:
    """``{cold_s, warm_s, ratio, setup_cold_s, setup_warm_s, load_1min, reference_s}`` of
    one config (fresh processes: a cold one, then ``warm_runs`` warm ones, the fastest
    counted; the reference program's compile seconds just before)."""
    load = os.getloadavg()[0]
    reference = reference_seconds(repeats=1)  # every round takes one: REPEATS per config
    with tempfile.TemporaryDirectory(prefix="corerl-compile-bench-") as tmp:
        cold = _one_run(config, Path(tmp))
        warms = [_one_run(config, Path(tmp)) for _ in range(warm_runs)]
    if cold["programs"] != "traced" or any(w["programs"] != "loaded" for w in warms):
        raise RuntimeError(f"{config.name}: expected a traced cold start and loaded warm ones,"
                           f" got {cold['programs']} and {[w['programs'] for w in warms]}")
    warm = min(warms, key=lambda m: m["compile_seconds"])
    return {"cold_s": cold["compile_seconds"], "warm_s": warm["compile_seconds"],
            "ratio": cold["compile_seconds"] / max(warm["compile_seconds"], 1e-9),
            "setup_cold_s": cold["setup_seconds"], "setup_warm_s": warm["setup_seconds"],
            "load_1min": load, "reference_s": reference}


REPEATS = {"full": 3, "quick": 2, "smoke": 1}
# Warm starts per cold one, the fastest counted: a warm start is about a second, and the
# one right after a cold start runs about 25 % slower than a later one (docs/performance.md).
WARM_RUNS = {"full": 2, "quick": 2, "smoke": 1}


def run(mode: str) -> dict:
    """Cold and warm compile seconds per config (median of ``REPEATS[mode]`` rounds);
    ``smoke``: the tiny test config only."""
    if mode == "smoke":
        configs = {"tiny (tests)": common.ROOT / "tests" / "configs" / "tiny.yaml"}
    else:
        configs = {name: common.ROOT / "configs" / f"{name}.yaml" for name in CONFIGS}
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
        m["ratio"] = statistics.median(x["ratio"] for x in ms)
        per[name] = m
        rows.append([f"`{name}`", f"{m['cold_s']:.1f}", _span(cold, 1), f"{m['warm_s']:.2f}",
                     f"{m['ratio']:.1f}x ({_span([x['ratio'] for x in ms], 1)})",
                     f"{m['setup_cold_s']:.1f} / {m['setup_warm_s']:.1f}",
                     _span(m["reference_runs"], 2), f"{m['cold_over_reference']:.1f}",
                     _span(loads, 1)])
    table = benchlib.md_table(
        ["config", "cold compile, median (s)", "cold, range", "warm, cached (s)",
         "cold / warm, median (range)", "set-up before it, cold / warm (s)",
         "reference program (s)", "cold / reference", "load (1 min)"], rows)
    res = {"configs": per, "table": table, "repeats": REPEATS[mode]}
    # per round, every config's cold seconds over their warm seconds (each config's cold
    # and warm starts are timed back to back)
    benchlib.put_rounds(res, "warm_speedup", [
        sum(ms[r]["cold_s"] for ms in runs.values())
        / max(sum(ms[r]["warm_s"] for ms in runs.values()), 1e-9)
        for r in range(REPEATS[mode])])
    res["worst_config_warm_speedup"] = min(m["ratio"] for m in per.values())
    return res


def _span(values, digits: int) -> str:
    lo, hi = min(values), max(values)
    return f"{lo:.{digits}f}" if lo == hi else f"{lo:.{digits}f}-{hi:.{digits}f}"


if __name__ == "__main__":
    sys.exit(benchlib.main_for("compile_times",
                               "Compile seconds per CPU config, cold and warm", run))
