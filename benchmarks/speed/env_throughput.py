"""(1) Environment throughput: our cartpole under jit + vmap vs gymnax and a NumPy loop.

    python benchmarks/speed/env_throughput.py [--quick | --smoke] [--out benchmarks/results]

Both JAX envs run ``lax.scan`` over T steps of a vmapped step with auto-reset (gymnax's
``step`` resets finished episodes itself; ours resets on ``done`` from a fresh random
start, the same work), a cheap policy computed from the observation, on ONE device
(which XLA:CPU may still spread over both cores' threads). Steps/s = batch x T / wall
time, compile time apart. The NumPy baseline is one environment stepped in a Python
loop, one process per core at once, against ours at batch 1024 on every core at once
(:func:`on_every_core`): both sides have the machine.
Ours and each peer are timed back to back in rounds (:func:`benchlib.alternate_pairs`)
and each ratio is the median of its per-round ratios.
"""

from __future__ import annotations

import sys
from pathlib import Path

if __name__ == "__main__":  # run as a file: import `benchmarks` from the repo root
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from corerl_jax.runtime.hostdevices import configure_host_devices

configure_host_devices([])  # one XLA device per core (before jax), for the NumPy pair

import time  # noqa: E402

from benchmarks.speed import benchlib  # noqa: E402

BATCHES = (1, 64, 1024, 16384)


def _scan_steps(batch: int) -> int:
    """Steps per call: about 0.1 s on an idle core at every batch, long enough that a
    loaded machine's time slices average out within a call."""
    return {1: 40_000, 64: 8_000, 1024: 1_000}.get(batch, 80)


def _side(f, state, key, work: int):
    """A side for :func:`benchlib.alternate_pairs`: one timed call of the compiled ``f``, after
    one untimed call."""
    import jax

    jax.block_until_ready(f(state, key))
    return benchlib.rate(lambda: jax.block_until_ready(f(state, key)), work)


def on_every_core(run, state, key, work: int):
    """``(side, info)``: ``jit(run)`` on every host device (one per core) at once, each on
    its own copy of ``state``: the batch per core times the cores, for the peers that run a
    process per core (:func:`peers.numpy_group`)."""
    import jax

    devices = jax.devices()
    states = [jax.device_put(state, d) for d in devices]
    keys = [jax.device_put(key, d) for d in devices]
    f = jax.jit(run)

    def go():
        jax.block_until_ready([f(s, k) for s, k in zip(states, keys, strict=True)])

    go()  # compiles for each device
    return benchlib.rate(go, len(devices) * work), {"devices": len(devices)}


def ours_program(batch: int, steps: int):
    """``(run, state)``: our cartpole's loop of ``steps`` vmapped steps of ``batch`` envs
    with auto-reset, and its first state."""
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

    return run, jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(0), batch))


def ours(batch: int, steps: int):
    """``(side, info)``: our cartpole, ``steps`` vmapped steps of ``batch`` envs."""
    import jax

    run, es0 = ours_program(batch, steps)
    t0 = time.perf_counter()
    f = jax.jit(run).lower(es0, jax.random.PRNGKey(1)).compile()
    compile_s = time.perf_counter() - t0
    return _side(f, es0, jax.random.PRNGKey(2), batch * steps), {"compile_seconds": compile_s,
                                                                  "compiled": f}


def gymnax(batch: int, steps: int):
    """``(side, info)``: gymnax CartPole-v1, the same loop (its ``step`` auto-resets)."""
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
    return _side(f, s0, jax.random.PRNGKey(2), batch * steps), {"compile_seconds": compile_s,
                                                                 "compiled": f}


ROUNDS = {"smoke": 3, "quick": 9, "full": 11}  # after one warm-up round
BEST_OF = 3  # each side the best of 3 calls, the pair's sides taking turns (a b a b a b):
            # one preempted call would otherwise decide a round
NUMPY_BEST_OF = 5  # the NumPy pair's calls take 20-80 ms: more turns for the same seconds


def run(mode: str) -> dict:
    import jax

    from benchmarks.speed import ab_chunk

    scale = {"smoke": 0.01, "quick": 0.5, "full": 1.0}[mode]
    sides, res = {}, {"batches": {}, "rounds": ROUNDS[mode]}
    batches = BATCHES[:3] if mode == "smoke" else BATCHES
    for b in batches:
        steps = max(10, int(_scan_steps(b) * scale))
        sides[f"ours_{b}"], o = ours(b, steps)
        try:
            sides[f"gymnax_{b}"], g = gymnax(b, steps)
        except benchlib.Skipped as e:
            g = {"skipped": str(e)}
        # program sizes, which do not drift: what each side's step loop compiles to
        for info in (o, g):
            if "compiled" in info:
                info["program"] = ab_chunk.hlo_size(info.pop("compiled").as_text())
        res["batches"][str(b)] = {"ours": o, "gymnax": g, "scan_steps": steps}
    from benchmarks.speed import peers

    np_steps = {"smoke": 200, "quick": 4000, "full": 20000}[mode]
    jax_steps = res["batches"]["1024"]["scan_steps"]  # the batch-1024 pair's steps per call
    sides["numpy"], res["numpy_single_env"] = peers.numpy_group(np_steps)
    sides["ours_1024_every_core"], res["ours_every_core"] = on_every_core(
        *ours_program(1024, jax_steps), jax.random.PRNGKey(2), 1024 * jax_steps)
    pairs = [(f"ours_{b}", f"gymnax_{b}") if f"gymnax_{b}" in sides else (f"ours_{b}",)
             for b in batches] + [("ours_1024_every_core", "numpy")]
    try:
        rounds, ratios = benchlib.alternate_pairs(
            sides, pairs, ROUNDS[mode], best_of=BEST_OF,
            best_of_pair={"ours_1024_every_core/numpy": NUMPY_BEST_OF})
    finally:
        sides["numpy"].close()
    res["rounds_rates"], res["rounds_ratios"] = rounds, ratios
    rows = []
    for b in batches:
        r = res["batches"][str(b)]
        r["ours"]["steps_per_second"] = benchlib.median(rounds[f"ours_{b}"])
        if f"gymnax_{b}" in rounds:
            r["gymnax"]["steps_per_second"] = benchlib.median(rounds[f"gymnax_{b}"])
        benchlib.put_rounds(r, "ours_over_gymnax", ratios.get(f"ours_{b}/gymnax_{b}"))
        gp, op = r["gymnax"].get("program", {}), r["ours"]["program"]
        rows.append([str(b), r["ours"]["steps_per_second"], r["gymnax"].get("steps_per_second"),
                     benchlib.fmt_rounds(r, "ours_over_gymnax"),
                     f"{op['kernels']} / {gp.get('kernels', '–')}",
                     f"{r['ours']['compile_seconds']:.1f}"])
        print(f"env batch {b}: ours {r['ours']['steps_per_second']:,.0f}/s, gymnax"
              f" {r['gymnax'].get('steps_per_second')}", flush=True)
    res["numpy_single_env"]["steps_per_second"] = benchlib.median(rounds["numpy"])
    res["ours_every_core"]["steps_per_second"] = benchlib.median(rounds["ours_1024_every_core"])
    for key, b in (("env_speedup_vs_gymnax_b1024", 1024), ("env_speedup_vs_gymnax_b1", 1)):
        benchlib.put_rounds(res, key, ratios.get(f"ours_{b}/gymnax_{b}"))
    benchlib.put_rounds(res, "env_speedup_vs_numpy", ratios["ours_1024_every_core/numpy"])
    skipped = res["batches"]["1024"]["gymnax"].get("skipped")
    res["table"] = (
        benchlib.md_table(["batch", "ours steps/s", "gymnax CartPole-v1 steps/s",
                           "ours / gymnax: median (min–max)", "kernels per program, ours /"
                           " gymnax", "ours compile s"], rows)
        + f"\n\nOne device, auto-reset in the loop; ours and each peer timed back to"
        f" back in {ROUNDS[mode]} rounds after a warm-up round, each side's rate the best of"
        f" {BEST_OF} calls, the ratios the median of the per-round ratios (min–max)."
        f"\n\nNumPy single env, Python loop, one process per core"
        f" ({res['numpy_single_env']['copies']} at once):"
        f" {res['numpy_single_env']['steps_per_second']:,.0f} steps/s in all; ours at batch"
        f" 1024 on every core at once ({res['ours_every_core']['devices']} devices):"
        f" {res['ours_every_core']['steps_per_second']:,.0f} steps/s; ours / NumPy ="
        f" {benchlib.fmt_rounds(res, 'env_speedup_vs_numpy', 1)} (each side the best of"
        f" {NUMPY_BEST_OF} calls)."
        + (f"\n\ngymnax skipped: {skipped}" if skipped else ""))
    return res


if __name__ == "__main__":
    sys.exit(benchlib.main_for("env_throughput", "Environment throughput", run))
