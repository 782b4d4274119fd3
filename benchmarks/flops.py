"""(3) How close to the limit: DDPG update FLOPs x updates/s vs the measured matmul peak.

    python benchmarks/flops.py [--quick | --smoke] [--out benchmarks/results]

FLOPs of ONE DDPG gradient step (batch 64), counted from the layer sizes: a dense
layer ``n_in -> n_out`` on B rows costs ``2 B n_in n_out`` forward; its backward costs the
same again for the weight gradient and again for the input gradient (when one is
needed). One step of ``corerl_jax.learners.ddpg.DDPG.learn`` is: the target actor and
target critic forward on ``s'``; the critic forward and backward (weights) on ``(s, u)``;
the actor forward, the updated critic forward, the critic backward to its action input
and the actor backward (weights). Acting (one row per env step) and Adam are counted
apart and are small. Achieved = FLOPs x measured updates/s of the sweep (one update
per env step once the buffer holds a batch); peak = float32 ``jnp.dot`` of large
square matrices, on one device and on all devices at once.
"""

from __future__ import annotations

import sys

from corerl_jax.hostdevices import configure_host_devices

configure_host_devices([])

import benchlib  # noqa: E402

OBS, ACT, BATCH = 4, 1, 64


def layers(hidden: tuple[int, int]) -> tuple[list, list]:
    h1, h2 = hidden
    actor = [(OBS, h1), (h1, h2), (h2, ACT)]
    critic = [(OBS, h1), (h1 + ACT, h2), (h2, 1)]  # the action enters at the 2nd layer
    return actor, critic


def update_flops(hidden: tuple[int, int], batch: int = BATCH) -> dict:
    """Matmul FLOPs of one DDPG gradient step, by part (see the module docstring)."""
    actor, critic = layers(hidden)
    mm = lambda ls: sum(2 * batch * i * o for i, o in ls)  # noqa: E731
    fwd_a, fwd_c = mm(actor), mm(critic)
    parts = {
        "target_forward": fwd_a + fwd_c,
        "critic_forward_backward": fwd_c + fwd_c + mm(critic[1:]),  # weights + inputs of 2, 3
        "actor_forward_backward": fwd_a + fwd_c + mm(critic[1:]) + fwd_a + mm(actor[1:]),
    }
    n_params = sum(i * o + o for i, o in actor + critic)
    # per env step: mu(s) on 1 row, Q'(., mu'(.)) on 2 rows (the adaptive TD error)
    acting = (mm(actor) + 2 * (mm(actor) + mm(critic))) // batch
    return {"matmul_flops": sum(parts.values()), "parts": parts, "params": n_params,
            "adam_and_soft_update_flops_approx": 2 * n_params * 12, "acting_flops_per_step": acting}


def matmul_peak(n: int, repeats: int) -> dict:
    import jax
    import jax.numpy as jnp

    devs = jax.devices()
    xs = [jax.device_put(jnp.ones((n, n), jnp.float32), d) for d in devs]
    f = jax.jit(lambda a: a @ a)
    for x in xs:
        jax.block_until_ready(f(x))
    one = benchlib.median(benchlib.timed(lambda: jax.block_until_ready(f(xs[0])), repeats))
    all_ = benchlib.median(benchlib.timed(
        lambda: jax.block_until_ready([f(x) for x in xs]), repeats))
    flops = 2 * n**3
    return {"n": n, "one_device_flops": flops / one, "all_devices_flops": len(devs) * flops / all_,
            "devices": len(devs)}


def run(mode: str, sweep: dict | None = None) -> dict:
    """``sweep``: a ``sweep_throughput`` result to take the CPU default's rate from."""
    import sweep_throughput as st

    peak = matmul_peak({"smoke": 256, "quick": 1024, "full": 2048}[mode],
                       {"smoke": 2, "quick": 3, "full": 5}[mode])
    best_peak = max(peak["one_device_flops"], peak["all_devices_flops"])
    res: dict = {"peak": peak, "configs": {}}
    rows = []
    ref = st.reference_grid(mode)
    cases = [("cpu_default", (16, 16) if mode == "smoke" else (64, 64), ref)]  # smoke: tiny
    if mode != "smoke":
        cases.append(("paper", (400, 300), 8 if mode == "quick" else 16))
    for name, hidden, n_runs in cases:
        reuse = [r for r in (sweep or {}).get("ours", {}).get("ddpg", []) if r["runs"] == n_runs]
        if name == "cpu_default" and reuse:
            m = reuse[0]  # the same program, measured by sweep_throughput in this run
        else:
            cfg = st.load_config("smoke" if mode == "smoke" else "ddpg", hidden=hidden)
            m = st.ours(cfg, n_runs, "smoke", repeats=1 if mode == "smoke" else 2)
        f = update_flops(hidden)
        per_step = f["matmul_flops"] + f["acting_flops_per_step"]
        achieved = per_step * m["steps_per_second"]
        res["configs"][name] = {"hidden": hidden, "runs": n_runs, **f, "sweep": m,
                                "achieved_flops": achieved,
                                "utilization": achieved / best_peak}
        rows.append([f"{hidden[0]}-{hidden[1]}", str(n_runs), f"{per_step / 1e6:.2f}",
                     m["steps_per_second"], f"{achieved / 1e9:.2f}",
                     f"{100 * achieved / best_peak:.2f} %"])
        print(f"flops {name}: {achieved / 1e9:.2f} GFLOP/s of {best_peak / 1e9:.1f}", flush=True)
    res["flop_utilization"] = res["configs"]["cpu_default"]["utilization"]
    res["flop_utilization_paper"] = res["configs"].get("paper", {}).get("utilization")
    res["table"] = (
        benchlib.md_table(["networks", "runs", "MFLOP per update (+acting)", "updates/s",
                           "achieved GFLOP/s", "of peak"], rows)
        + f"\n\nPeak: float32 matmul {peak['n']}x{peak['n']}:"
        f" {peak['one_device_flops'] / 1e9:.1f} GFLOP/s on one device,"
        f" {peak['all_devices_flops'] / 1e9:.1f} GFLOP/s on all {peak['devices']} at once"
        " (the larger is the reference).")
    return res


if __name__ == "__main__":
    sys.exit(benchlib.main_for("flops", "How close to the matmul peak", run))
