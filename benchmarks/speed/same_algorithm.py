"""(2e) TD3 and SAC grids against rejax's and SBX's: the same algorithm on both sides.

    python benchmarks/speed/same_algorithm.py [--quick | --smoke] [--peer-python PATH]
        [--out benchmarks/results]

Ours: the sweep's own program (``sweep_throughput.grid_sides``: jit of vmap over the
grid, sharded over one XLA device per core) on the first 36 runs of
``configs/cartpole_td3_cpu.yaml`` and ``configs/cartpole_sac_cpu.yaml`` (6 λ variants
and the adaptive rule, evaluation off), compiled once, compile seconds apart, with
:data:`LIKE_PEERS`: the critics take the action at their input, and TD3's delayed actor
step follows the loop's env steps (``delay_clock: steps``, rejax's schedule). TD3 with
the default ``delay_clock: updates`` (each run's own update counter, which under vmap
computes the actor step at every update) is timed too, ``speedup_vs_rejax_td3_updates``:
the two TD3 rows' ratio is what the loop's clock buys. Against:

* rejax TD3 and SAC (``peers.rejax_td3`` at policy delay 2, ``peers.rejax_sac``) on our
  cartpole as a gymnax env, the same 36 runs vmapped and split over the same devices,
  the same env steps per run per call as one chunk of ours, the same 64-64 ReLU
  networks, batch 64 and one update per env step;
* SBX TD3 (``peers.sbx_td3``, JAX, one run per process), one process per core, as SB3
  is timed: what an SB3 user picks for speed. It needs sbx-rl, torch and
  stable-baselines3; ``--peer-python`` (or ``$CORERL_JAX_PEER_PYTHON``) names an
  interpreter that has them when this one does not.

Each pair is timed back to back in rounds (``sweep_throughput.measure_rounds``: one
warm-up round, then 3 / 7 / 9 rounds, each side the best of 2 turns, the order reversed
every other round); ``speedup_vs_rejax_td3`` (``_config``), ``speedup_vs_rejax_sac`` and
``speedup_vs_sbx_td3`` are the medians of the per-round ratios (ours over theirs), with
their rounds and ``[min, max]``. The 1-minute load average is recorded before and after.
``--smoke`` runs the tiny TD3 and SAC test configs at 4 runs and no peer: it checks the
code, its numbers mean nothing.
"""

from __future__ import annotations

import sys
from pathlib import Path

if __name__ == "__main__":  # run as a file: import `benchmarks` from the repo root
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from corerl_jax.runtime.hostdevices import configure_host_devices

configure_host_devices([])  # one XLA device per core, as the sweep does (before jax)

import os  # noqa: E402

from benchmarks.speed import benchlib  # noqa: E402
from benchmarks.speed import sweep_throughput as st  # noqa: E402

CONFIGS = {"td3": "configs/cartpole_td3_cpu.yaml", "sac": "configs/cartpole_sac_cpu.yaml"}
SMOKE_CONFIGS = {"td3": "tests/configs/tiny_td3.yaml", "sac": "tests/configs/tiny_sac.yaml"}
# What our side changes in the configs to be the peers' algorithm: the critics take the
# action at their input (rejax's, SBX's), and TD3's actor moves every 2nd env step of the
# loop (rejax's schedule, one clock for the grid) rather than every 2nd update of each run.
LIKE_PEERS = {"td3": {"critic_action_layer": 1, "delay_clock": "steps"},
              "sac": {"critic_action_layer": 1}}
PAIRS = [("td3_grid", "rejax_td3"), ("td3_grid_updates", "rejax_td3"), ("td3_grid", "sbx_td3"),
         ("sac_grid", "rejax_sac")]
# headline key -> (ours, theirs), and the table's label of the peer
RATIOS = {"speedup_vs_rejax_td3": ("td3_grid", "rejax_td3"),
          "speedup_vs_rejax_td3_updates": ("td3_grid_updates", "rejax_td3"),
          "speedup_vs_sbx_td3": ("td3_grid", "sbx_td3"),
          "speedup_vs_rejax_sac": ("sac_grid", "rejax_sac")}
OURS_NOTE = {"td3_grid_updates": "; ours as in the row above but `delay_clock: updates` (the"
             " default): the actor every 2nd update of each run, computed at every update"
             " under vmap"}
OURS = {"td3_grid": "TD3, like the peers", "td3_grid_updates": "TD3, delay on each run's updates",
        "sac_grid": "SAC, like the peers"}
LABELS = {"rejax_td3": "rejax TD3, vmapped over the same runs and devices",
          "sbx_td3": "SBX TD3 (JAX), one run per core",
          "rejax_sac": "rejax SAC, vmapped over the same runs and devices"}


def our_configs(mode: str) -> dict:
    """``{side: (algo, config)}``: TD3 and SAC with :data:`LIKE_PEERS`, and TD3 so but with
    its default ``delay_clock: updates`` (what the loop's clock buys, apart)."""
    import dataclasses

    out = {}
    for algo in ("td3", "sac"):
        cfg = st.load_config((SMOKE_CONFIGS if mode == "smoke" else CONFIGS)[algo])
        like = dataclasses.replace(getattr(cfg, algo), **LIKE_PEERS[algo])
        out[f"{algo}_grid"] = algo, dataclasses.replace(cfg, **{algo: like})
        if algo == "td3":
            updates = dataclasses.replace(like, delay_clock="updates")
            out["td3_grid_updates"] = algo, dataclasses.replace(cfg, td3=updates)
    return out


def peer_sides(mode: str, ref: int, per_run: int, steps: int) -> tuple[dict, dict]:
    """``(sides, infos)`` of the peers (None and the reason where one is missing or, in
    smoke mode, not run)."""
    from benchmarks.speed import peers

    if mode == "smoke":
        return dict.fromkeys(LABELS), {k: {"skipped": "not run in smoke mode"} for k in LABELS}
    sides, infos = {}, {}
    sides["rejax_td3"], infos["rejax_td3"] = st._peer(peers.rejax_td3, ref, per_run, 2)
    sides["rejax_sac"], infos["rejax_sac"] = st._peer(peers.rejax_sac, ref, per_run)
    sides["sbx_td3"], infos["sbx_td3"] = st._peer(peers.sbx_group, steps)
    return sides, infos


def run(mode: str) -> dict:
    ref = st.reference_grid(mode)
    load_start = os.getloadavg()[0]
    sides, infos = {}, {}
    for name, (algo, cfg) in our_configs(mode).items():
        grids, info = st.grid_sides(cfg, ref, mode)
        changes = {k: getattr(getattr(cfg, algo), k) for k in LIKE_PEERS[algo]}
        sides[name], infos[name] = grids["grid"], {**info, "algo": algo, "changes": changes}
        per_run = grids["grid"].C * grids["grid"].g.env.episode_steps
        print(f"ours {OURS[name]}, {ref} runs: compiled in {info['compile_seconds']:.1f} s",
              flush=True)
    steps = {"smoke": 50, "quick": 300, "full": 1500}[mode]
    peer, peer_infos = peer_sides(mode, ref, per_run, steps)
    sides.update(peer)
    infos.update(peer_infos)
    try:
        rates, ratios = st.measure_rounds(sides, PAIRS, infos, mode)
    finally:
        if sides.get("sbx_td3") is not None:
            sides["sbx_td3"].close()
    res = {"reference_runs": ref, "rounds": st.ROUNDS[mode], "steps_per_run_per_call": per_run,
           "load_1min_before": load_start, "load_1min_after": os.getloadavg()[0],
           "ours": {k: infos[k] for k in OURS},
           "peers": {k: infos[k] for k in LABELS}, "rounds_rates": rates,
           "rounds_ratios": ratios}
    for key, (a, b) in RATIOS.items():
        benchlib.put_rounds(res, key, ratios.get(f"{a}/{b}"))
        print(f"{key}: {benchlib.fmt_rounds(res, key)}", flush=True)
    res["table"] = table(res)
    return res


def table(res: dict) -> str:
    rows = []
    for key, (a, b) in RATIOS.items():
        ours, p = res["ours"][a], res["peers"][b]
        theirs = p.get("steps_per_second", p.get("skipped", "–"))
        compile_s = p.get("compile_seconds", p.get("setup_seconds"))
        rows.append([LABELS[b], OURS[a], theirs, ours.get("steps_per_second"),
                     benchlib.fmt_rounds(res, key),
                     f"{ours['compile_seconds']:.1f} / " + benchlib.fmt(compile_s, 1),
                     p.get("note", "") + OURS_NOTE.get(a, "")])
    t = benchlib.md_table(["peer", "learner", "their env steps/s",
                           f"ours ({res['reference_runs']} runs)",
                           "ours / theirs: median (min–max)", "compile s, ours / theirs",
                           "differences"], rows)
    return t + (
        f"\n\nRatios: ours and each peer timed back to back in {res['rounds']} rounds after a"
        f" warm-up round, each side the best of {st.BEST_OF} turns, the order reversed every"
        " other round; the rates are medians over the rounds and count every core's runs;"
        f" {res['steps_per_run_per_call']} env steps per run per call on both vmapped sides."
        " Compile seconds are apart from the rates (SBX: its processes' start, imports, jit"
        f" and 200 warm-up steps). 1-minute load average {res['load_1min_before']:.1f} before,"
        f" {res['load_1min_after']:.1f} after.")


if __name__ == "__main__":
    sys.exit(benchlib.main_for("same_algorithm", "TD3 and SAC against rejax and SBX, the"
                               " same algorithm on both sides", run))
