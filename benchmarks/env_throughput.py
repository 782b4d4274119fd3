"""(1) Environment throughput: our cartpole under jit + vmap vs gymnax and a NumPy loop.

    python benchmarks/env_throughput.py [--quick | --smoke] [--out benchmarks/results]

Both JAX envs run ``lax.scan`` over T steps of a vmapped step with auto-reset (gymnax's
``step`` resets finished episodes itself; ours resets on ``done`` from a fresh random
start, the same work), a cheap policy computed from the observation, on ONE device
(one core). Steps/s = batch x T / wall time, median of repeats, compile time apart.
The NumPy baseline is one environment stepped in a Python loop.
"""

from __future__ import annotations

import sys
import time

import benchlib
import numpy as np

BATCHES = (1, 64, 1024, 16384)


def _scan_steps(batch: int) -> int:
    return 2000 if batch <= 64 else (500 if batch <= 1024 else 50)


def ours(batch: int, steps: int, repeats: int) -> dict:
    import jax
    import jax.numpy as jnp

    import envs_jax

    env = envs_jax.make("cartpole")

    def step(es, key):
        action = 10.0 * jnp.tanh(es.obs[2:3] * 5.0)
        es = env.step(es, action)
        fresh = env.reset(key)
        return jax.tree.map(lambda a, b: jnp.where(es.done > 0, a, b), fresh, es)

    def run(es, key):
        def body(es, k):
            ks = jax.random.split(k, batch)
            es = jax.vmap(step)(es, ks)
            return es, None

        es, _ = jax.lax.scan(body, es, jax.random.split(key, steps))
        return es

    es0 = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(0), batch))
    t0 = time.perf_counter()
    f = jax.jit(run).lower(es0, jax.random.PRNGKey(1)).compile()
    compile_s = time.perf_counter() - t0
    key = jax.random.PRNGKey(2)
    times = benchlib.timed(lambda: jax.block_until_ready(f(es0, key)), repeats)
    return {"steps_per_second": batch * steps / benchlib.median(times),
            "compile_seconds": compile_s}


def gymnax(batch: int, steps: int, repeats: int) -> dict:
    gx = benchlib.need("gymnax")
    import jax
    import jax.numpy as jnp

    env, params = gx.make("CartPole-v1")

    def run(state, key):
        def body(state, k):
            ks = jax.random.split(k, batch)
            action = (state.theta > 0).astype(jnp.int32)
            _, state, *_ = jax.vmap(env.step, in_axes=(0, 0, 0, None))(ks, state, action, params)
            return state, None

        state, _ = jax.lax.scan(body, state, jax.random.split(key, steps))
        return state

    _, s0 = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(jax.random.PRNGKey(0), batch),
                                                   params)
    t0 = time.perf_counter()
    f = jax.jit(run).lower(s0, jax.random.PRNGKey(1)).compile()
    compile_s = time.perf_counter() - t0
    key = jax.random.PRNGKey(2)
    times = benchlib.timed(lambda: jax.block_until_ready(f(s0, key)), repeats)
    return {"steps_per_second": batch * steps / benchlib.median(times),
            "compile_seconds": compile_s}


def numpy_loop(steps: int, repeats: int) -> dict:
    env = benchlib.NumpyCartPole()

    def go():
        x = env.reset()
        for _ in range(steps):
            x, _, trunc = env.step(10.0 * np.tanh(5.0 * x[2]))
            if trunc:
                x = env.reset()

    return {"steps_per_second": steps / benchlib.median(benchlib.timed(go, repeats))}


def run(mode: str) -> dict:
    repeats = {"smoke": 1, "quick": 3, "full": 5}[mode]
    scale = {"smoke": 0.01, "quick": 0.2, "full": 1.0}[mode]
    rows, res = [], {"batches": {}}
    for b in (BATCHES[:3] if mode == "smoke" else BATCHES):
        steps = max(10, int(_scan_steps(b) * scale))
        o = ours(b, steps, repeats)
        try:
            g = gymnax(b, steps, repeats)
        except benchlib.Skipped as e:
            g = {"skipped": str(e)}
        res["batches"][str(b)] = {"ours": o, "gymnax": g, "scan_steps": steps}
        gs = g.get("steps_per_second")
        rows.append([str(b), o["steps_per_second"], gs, benchlib.ratio(o["steps_per_second"], gs),
                     f"{o['compile_seconds']:.1f}"])
        print(f"env batch {b}: ours {o['steps_per_second']:,.0f}/s, gymnax {gs}", flush=True)
    npl = numpy_loop({"smoke": 200, "quick": 2000, "full": 20000}[mode], repeats)
    res["numpy_single_env"] = npl
    b1024 = res["batches"]["1024"]
    ours1024 = b1024["ours"]["steps_per_second"]
    res["env_speedup_vs_gymnax_b1024"] = benchlib.ratio(
        ours1024, b1024["gymnax"].get("steps_per_second"))
    res["env_speedup_vs_numpy"] = benchlib.ratio(ours1024, npl["steps_per_second"])
    skipped = b1024["gymnax"].get("skipped")
    res["table"] = (
        benchlib.md_table(["batch", "ours steps/s", "gymnax CartPole-v1 steps/s", "ours / gymnax",
                           "ours compile s"], rows)
        + f"\n\nNumPy single env, Python loop: {npl['steps_per_second']:,.0f} steps/s; ours at"
        f" batch 1024 / NumPy = {benchlib.fmt(res['env_speedup_vs_numpy'], 1)}x. One device"
        " (one core), auto-reset in the loop, median of repeats."
        + (f"\n\ngymnax skipped: {skipped}" if skipped else ""))
    return res


if __name__ == "__main__":
    sys.exit(benchlib.main_for("env_throughput", "Environment throughput", run))
