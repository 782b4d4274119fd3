"""(3) How close to the limit: DDPG update FLOPs x updates/s vs the measured matmul peak.

    python benchmarks/speed/flops.py [--quick | --smoke] [--out benchmarks/results]

FLOPs of ONE DDPG gradient step (batch 64), counted from the layer sizes: a dense
layer ``n_in -> n_out`` on B rows costs ``2 B n_in n_out`` forward; its backward costs the
same again for the weight gradient and again for the input gradient (when one is
needed). One step of ``corerl_jax.learners.ddpg.DDPG.learn`` is: the target actor and
target critic forward on ``s'``; the critic forward and backward (weights) on ``(s, u)``;
the actor forward, the updated critic forward, the critic backward to its action input
and the actor backward (weights). Acting (one row per env step) and Adam are counted
apart and are small. Achieved = FLOPs x measured updates/s of the sweep (one update
per env step once the buffer holds a batch); peak = float32 ``jnp.dot`` of large
square matrices, on one device and on all devices at once. The grid and the peak are
timed back to back in rounds (:func:`benchlib.alternate_pairs`), so a drifting
machine moves both.
"""

from __future__ import annotations

import sys
from pathlib import Path

if __name__ == "__main__":  # run as a file: import `benchmarks` from the repo root
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from corerl_jax.runtime.hostdevices import configure_host_devices

configure_host_devices([])

from benchmarks.speed import benchlib  # noqa: E402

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


def _rounds(cfg, n_runs: int, mode: str) -> tuple[dict, dict]:
    """``(rates, ratios)`` of a grid's chunks (one episode each) and the matmul peak,
    alternated in rounds (:func:`benchlib.alternate_pairs`)."""
    from benchmarks.speed import sweep_throughput as st

    sides, _ = st.grid_sides(cfg, n_runs, "smoke")
    peak, _ = benchlib.matmul_peak_side(PEAK_N[mode])
    # three turns each: the 400-300 grid's parameters, targets and Adam moments (31 MB at 8
    # runs) exceed the cache, so the machine's memory traffic slows it for seconds at a time
    # (by up to 20 % between rounds) while the peak's matmul stays in cache and hardly moves
    return benchlib.alternate_pairs({"grid": sides["grid"], "matmul_peak": peak},
                                    [("grid", "matmul_peak")], st.ROUNDS[mode], best_of=3)


PEAK_N = {"smoke": 256, "quick": 1024, "full": 2048}


def run(mode: str, sweep: dict | None = None) -> dict:
    """``sweep``: a ``sweep_throughput`` result whose DDPG rounds (the CPU default's grid
    and the matmul peak, alternated) give the CPU default's utilisation."""
    from benchmarks.speed import sweep_throughput as st

    res: dict = {"peak_n": PEAK_N[mode], "configs": {}}
    rows = []
    ref = st.reference_grid(mode)
    cases = [("cpu_default", (16, 16) if mode == "smoke" else (64, 64), ref)]  # smoke: tiny
    if mode != "smoke":
        cases.append(("paper", (400, 300), 8 if mode == "quick" else 16))
    for name, hidden, n_runs in cases:
        rates = (sweep or {}).get("rounds_rates", {}).get("ddpg", {})
        ratios = (sweep or {}).get("rounds_ratios", {}).get("ddpg", {})
        if not (name == "cpu_default" and "grid/matmul_peak" in ratios):
            # (else: the same program and peak, timed in sweep_throughput's rounds)
            cfg = st.load_config("smoke" if mode == "smoke" else "ddpg", hidden=hidden)
            rates, ratios = _rounds(cfg, n_runs, mode)
        f = update_flops(hidden)
        per_step = f["matmul_flops"] + f["acting_flops_per_step"]
        util = [per_step * r for r in ratios["grid/matmul_peak"]]  # the adjacent calls
        key = "flop_utilization" if name == "cpu_default" else "flop_utilization_paper"
        benchlib.put_rounds(res, key, util)
        rate, peak = benchlib.median(rates["grid"]), benchlib.median(rates["matmul_peak"])
        res["configs"][name] = {"hidden": hidden, "runs": n_runs, **f,
                                "steps_per_second": rate, "peak_flops": peak,
                                "achieved_flops": per_step * rate,
                                "rounds_rates": {k: rates[k] for k in ("grid", "matmul_peak")},
                                "rounds_ratios": {"grid/matmul_peak": ratios["grid/matmul_peak"]}}
        rows.append([f"{hidden[0]}-{hidden[1]}", str(n_runs), f"{per_step / 1e6:.2f}", rate,
                     f"{per_step * rate / 1e9:.2f}", f"{peak / 1e9:.1f}",
                     benchlib.fmt_rounds(res, key, percent=True)])
        print(f"flops {name}: {per_step * rate / 1e9:.2f} GFLOP/s of {peak / 1e9:.1f}",
              flush=True)
    res.setdefault("flop_utilization_paper", None)
    res["table"] = (
        benchlib.md_table(["networks", "runs", "MFLOP per update (+acting)", "updates/s",
                           "achieved GFLOP/s", "peak GFLOP/s", "of peak: median (min–max)"],
                          rows)
        + f"\n\nPeak: float32 matmul {PEAK_N[mode]}x{PEAK_N[mode]}, the better of one device"
        " and all devices at once, timed right after or before the grid in each round (median"
        " of the per-round utilisations).")
    return res


if __name__ == "__main__":
    sys.exit(benchlib.main_for("flops", "How close to the matmul peak", run))
