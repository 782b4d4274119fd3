"""(2) Sweep throughput (env steps/s including learning) vs grid size, and vs peers.

    python benchmarks/speed/sweep_throughput.py [--quick | --smoke] [--out benchmarks/results]

Ours: the sweep's own program (``corerl_jax.sweep.compile_sweep``: jit of vmap over the
grid, sharded over the host devices, one per core) for DDPG and PPO on the CPU configs,
at 1, 4, 16, 36 and 64 runs; compile time apart; chunks after a warm-up chunk. At the
reference size (36 runs) ours and each peer are timed back to back in rounds
(:func:`benchlib.alternate_pairs`: one warm-up round, then ``ROUNDS[mode]`` rounds, the
order reversed every other round, each side the best of ``BEST_OF`` turns, or of
``BEST_OF_PAIR``'s), each ratio the median of its per-round ratios, with their min-max.
Every peer has the cores our grid has: a peer that runs one run per process runs one per
core at once. Against, in the same process unless said:

(a) ``sequential``: the same learner one run at a time on each core (``jit(run_chunk)``,
    compiled once, a call per run, the runs dealt out over the host devices; 4 runs in
    quick mode, their steps/s against the grid's);
(b) ``python_loop``: a per-step Python loop in the style of the original TF1 code (host
    dispatch every step: jitted actor and update, NumPy env and replay buffer), one
    process per core (``benchmarks/speed/peers.py``);
(c) Stable-Baselines3 DDPG (PyTorch CPU, one thread) on our cartpole as a gymnasium env,
    the prior mixed in a wrapper, one process per core; (d) rejax TD3 and PPO on our
    cartpole as a gymnax env, vmapped over the same 36 runs and split over the same
    devices, the same env steps per call as one chunk of ours (rejax TD3 against our DDPG;
    TD3 and SAC against ours: ``same_algorithm.py``). Ratios: ours (36 runs) over theirs.
``bare_update_limit_steps_per_s`` is the ceiling of the DDPG grid (:func:`bare_side`,
the vmapped update alone, from a full buffer) and ``fraction_of_limit`` the full-buffer
grid's env steps/s over it, the two timed back to back. The DDPG rounds also pair the
grid with the matmul peak, for ``flops.py``'s utilisation.
``--smoke`` runs the tiny test config (16-16 networks) at 1 and 4 runs, DDPG only, and
no third-party peer: it checks that the code runs, its numbers mean nothing.
"""

from __future__ import annotations

import sys
from pathlib import Path

if __name__ == "__main__":  # run as a file: import `benchmarks` from the repo root
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from corerl_jax.runtime.hostdevices import configure_host_devices

configure_host_devices([])  # one XLA device per core, as the sweep does (before jax)

import dataclasses  # noqa: E402
import math  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from benchmarks import common  # noqa: E402
from benchmarks.speed import benchlib  # noqa: E402

CONFIGS = {"ddpg": "configs/cartpole_ddpg_cpu.yaml", "ppo": "configs/cartpole_ppo_cpu.yaml",
           "smoke": "tests/configs/tiny.yaml"}
GRID_SIZES = (1, 4, 16, 36, 64)
REFERENCE_GRID = 36  # the size the speedup_* keys are taken at (smoke: 4)


def reference_grid(mode: str) -> int:
    return 4 if mode == "smoke" else REFERENCE_GRID


def load_config(algo: str, **ddpg_changes):
    """The CPU config of ``algo`` (``"smoke"``: tiny DDPG; or a path), evaluation off.

    The peers are timed without evaluation (rejax's eval callback is a no-op), so ours is
    too (``sweep.eval_every: 0``): with 10 envs per PPO update and ``eval_every: 10``,
    every PPO iteration also ran an evaluation rollout, a third of its env steps, not
    counted. What stays, and has no switch: the PRIOR rollout from the same starts that
    gives each episode's prior return (one per DDPG episode, one per PPO iteration).
    """
    from corerl_jax import config as config_lib

    cfg = config_lib.load(common.ROOT / CONFIGS.get(algo, algo))  # a key, or a config's path
    cfg = dataclasses.replace(cfg, sweep=dataclasses.replace(cfg.sweep, eval_every=0))
    if ddpg_changes:
        cfg = dataclasses.replace(cfg, ddpg=dataclasses.replace(cfg.ddpg, **ddpg_changes))
    return cfg


def grid_inputs(cfg, n_runs: int):
    """HParams and seed indices of the first ``n_runs`` of a grid (all variants mixed)."""
    from corerl_jax import config as config_lib
    from corerl_jax import grid as grid_lib

    vs = grid_lib.variants(cfg)
    seeds = math.ceil(n_runs / len(vs))
    cfg = config_lib.validate(dataclasses.replace(cfg, sweep=dataclasses.replace(
        cfg.sweep, seeds=seeds)))
    hp = grid_lib.hparams(cfg, vs)
    idx = grid_lib.seed_indices(cfg, len(vs))
    # interleave variants so that any prefix mixes them: run g -> (g % V, g // V)
    order = np.array([(g % len(vs)) * seeds + g // len(vs) for g in range(len(vs) * seeds)])
    pick = lambda x: np.asarray(x)[order[:n_runs]]  # noqa: E731
    import jax

    return jax.tree.map(pick, hp), pick(idx)


def chunk_episodes(agent, algo: str, mode: str) -> int:
    if algo == "ppo":
        return agent.config.n_envs * (2 if mode == "full" else 1)
    return {"smoke": 1, "quick": 2, "full": 5}[mode]


@dataclasses.dataclass
class Grid:
    """The sweep's program and inputs for the first ``n_runs`` runs of a config's grid."""

    env: object
    agent: object
    prior: object  # on the devices, replicated
    prog: object  # sweep.compile_sweep's Compiled
    hp: object  # on the devices, split over the grid axis
    idx: object
    n_dev: int
    n_pad: int
    n_runs: int  # of them real (the rest pads the grid to the devices)

    def init_state(self, full_buffer: bool = False):
        """Fresh states of every run; ``full_buffer``: a DDPG buffer marked full (its
        zeros are sampled like any data: what a late-training update costs)."""
        import jax.numpy as jnp

        state = self.prog.init(np.uint32(0), self.idx, self.hp)
        if full_buffer:
            full = jnp.full_like(state.buffer.size, self.agent.config.buffer_size)
            state = state.replace(buffer=state.buffer.replace(size=full))
        return state


def grid(cfg, n_runs: int) -> Grid:
    """:class:`Grid` of ``cfg``: ``n_runs`` runs padded to the devices, as the sweep does."""
    import jax

    from corerl_jax import grid as grid_lib
    from corerl_jax import sweep as sweep_lib

    env = sweep_lib.make_env(cfg)
    agent = sweep_lib.make_agent(cfg, env)
    n_dev = min(len(jax.devices()), n_runs)
    n_pad = math.ceil(n_runs / n_dev) * n_dev
    hp, idx = grid_inputs(cfg, n_runs)
    hp, idx = grid_lib.pad(hp, n_pad), grid_lib.pad(idx, n_pad)
    prog = sweep_lib.compile_sweep(agent, n_dev)
    return Grid(env, agent, sweep_lib.to_devices(sweep_lib.make_prior(cfg, env), prog.replicated),
                prog, sweep_lib.to_devices(hp, prog.sharding),
                sweep_lib.to_devices(idx, prog.sharding), n_dev, n_pad, n_runs)


class Chunks:
    """A side for :func:`benchlib.alternate_pairs`: the next chunk of a grid's compiled program,
    continued from the last call's state; returns env steps/s (padded runs not counted)."""

    def __init__(self, g: Grid, chunk, C: int, state, data):
        self.g, self.chunk, self.C, self.state, self.data = g, chunk, C, state, data
        self.calls = 0
        self.steps = g.n_runs * C * g.env.episode_steps

    def __call__(self) -> float:
        import jax

        eps = np.arange(self.calls * self.C, (self.calls + 1) * self.C, dtype=np.int32)
        t0 = time.perf_counter()
        self.state, m = self.chunk(self.state, self.g.hp, self.g.prior, eps, np.int32(10_000),
                                   self.data)
        jax.block_until_ready(m)
        self.calls += 1
        return self.steps / (time.perf_counter() - t0)


def grid_sides(cfg, n_runs: int, mode: str, full_buffer_too: bool = False):
    """``({"grid": Chunks[, "grid_full": Chunks]}, info)``: the sweep program on ``n_runs``
    runs, compiled once (``info["compile_seconds"]``), one warm-up chunk run on each state.

    ``grid`` starts from fresh states, so after its warm-up chunk a DDPG buffer holds a
    few episodes: early training. ``grid_full`` runs the same program from states whose
    buffers are marked full, as late training and as :func:`bare_side`.
    """
    from corerl_jax import sweep as sweep_lib

    g = grid(cfg, n_runs)
    C = chunk_episodes(g.agent, cfg.algo, mode)
    t0 = time.perf_counter()
    state = g.init_state()
    data = sweep_lib.to_devices(g.prog.env_data, g.prog.replicated)
    chunk = g.prog.chunk.lower(state, g.hp, g.prior, np.arange(C, dtype=np.int32),
                               np.int32(10_000), data).compile()
    info = {"runs": n_runs, "devices": g.n_dev, "chunk_episodes": C,
            "compile_seconds": time.perf_counter() - t0}
    sides = {"grid": Chunks(g, chunk, C, state, data)}
    if full_buffer_too:
        sides["grid_full"] = Chunks(g, chunk, C, g.init_state(full_buffer=True), data)
    for side in sides.values():
        side()  # warm-up: fills the buffer of a fresh state
    return sides, info


def ours(cfg, n_runs: int, mode: str, repeats: int) -> dict:
    """The sweep program on ``n_runs`` runs on its own: compile seconds and env steps/s,
    the median of ``repeats`` chunks after a warm-up chunk (for scaling rows and other
    sections; ratios to peers come from rounds, see :func:`run`)."""
    sides, info = grid_sides(cfg, n_runs, mode)
    return {**info, "steps_per_second": benchlib.median([sides["grid"]()
                                                         for _ in range(repeats)])}


def bare_side(cfg, n_runs: int, mode: str):
    """``(side, info)``: the ceiling of an off-policy grid, the vmapped update alone.

    One ``agent.learn`` per agent (DDPG, TD3, SAC: its sample, gradient steps, targets) on
    a batch from a FULL buffer of the config's size, ``n_runs`` agents sharded like the
    sweep, no env, prior or mixing: what every env step of a training episode costs at
    least (one update per step). The side returns agent updates/s."""
    import jax
    import jax.numpy as jnp

    g = grid(cfg, n_runs)
    agent, prog, hp = g.agent, g.prog, g.hp
    K = {"smoke": 20, "quick": 200, "full": 500}[mode]  # updates per call

    def updates(ts, hp):
        def one(ts, xs):
            key, clock = xs  # the loop's clock, unbatched as in the sweep (TD3's delay_clock)
            extra = {"clock": clock} if agent.learn_takes_clock else {}
            ts, c_loss, *_ = agent.learn(ts, hp, key, jnp.array(True), **extra)
            return ts, c_loss
        keys = jax.random.split(ts.key, K)
        return jax.lax.scan(one, ts, (keys, jnp.arange(K)))

    fn = jax.jit(jax.vmap(updates), donate_argnums=0, out_shardings=prog.sharding)
    box = [g.init_state(full_buffer=True)]
    t0 = time.perf_counter()
    compiled = fn.lower(box[0], hp).compile()
    compile_s = time.perf_counter() - t0

    def call():
        box[0], loss = compiled(box[0], hp)
        jax.block_until_ready(loss)

    call()  # warm-up
    return benchlib.rate(call, n_runs * K), {"runs": n_runs, "devices": g.n_dev,
                                             "updates_per_call": K, "compile_seconds": compile_s}


def sequential_side(cfg, n_runs: int, mode: str):
    """``(side, info)``: (a) the same learner, one run at a time on each core: each call
    runs the next chunk of every run, a call of ``jit(run_chunk)`` (compiled once) per run,
    the runs dealt out over the host devices (one per core) and dispatched without waiting,
    so that every core runs one run at a time (as the grid has every core); returns env
    steps/s over all runs."""
    import jax

    from corerl_jax import grid as grid_lib
    from corerl_jax import sweep as sweep_lib

    env = sweep_lib.make_env(cfg)
    agent = sweep_lib.make_agent(cfg, env)
    prior = sweep_lib.make_prior(cfg, env)
    hp, idx = grid_inputs(cfg, n_runs)
    C = chunk_episodes(agent, cfg.algo, mode)
    n_ep = np.int32(10_000)
    devices = jax.devices()[:n_runs]
    on = [devices[g % len(devices)] for g in range(n_runs)]  # run g's device
    init = jax.jit(lambda i, h: agent.init(grid_lib.run_key(0, i), h))
    chunk = jax.jit(agent.run_chunk)
    hps = [jax.device_put(jax.tree.map(lambda x, g=g: x[g], hp), on[g]) for g in range(n_runs)]
    priors = {d: jax.device_put(prior, d) for d in devices}
    t0 = time.perf_counter()
    states = [init(jax.device_put(idx[g], on[g]), hps[g]) for g in range(n_runs)]
    jax.block_until_ready(chunk(states[0], hps[0], priors[on[0]],
                                np.arange(C, dtype=np.int32), n_ep))
    compile_s = time.perf_counter() - t0  # (compile and one chunk)
    calls = [0]

    def call():
        eps = np.arange(calls[0] * C, (calls[0] + 1) * C, dtype=np.int32)
        for g in range(n_runs):
            states[g], _ = chunk(states[g], hps[g], priors[on[g]], eps, n_ep)
        jax.block_until_ready(states)
        calls[0] += 1

    call()  # warm-up: fills each run's buffer (and compiles for the other devices)
    return benchlib.rate(call, n_runs * C * env.episode_steps), {
        "runs": n_runs, "devices": len(devices), "chunk_episodes": C,
        "compile_seconds": compile_s,
        "note": f"one run at a time per core ({len(devices)} at once), each run's next chunk"
                " per call"}


def _peer(fn, *args):
    """``(side, info)`` of a peer, or ``(None, {"skipped": why})``: a peer that is missing
    or fails is reported, not dropped."""
    try:
        return fn(*args)
    except benchlib.Skipped as e:
        print(f"skipped: {e}", flush=True)
        return None, {"skipped": str(e)}
    except Exception as e:
        print(f"failed: {type(e).__name__}: {e}", flush=True)
        return None, {"skipped": f"failed: {type(e).__name__}: {e}"}


ROUNDS = {"smoke": 3, "quick": 7, "full": 9}  # timed rounds, after one warm-up round
BEST_OF = 2  # calls per side and pair in a round, the best one counted
# The grid against one run at a time takes more turns: the grid's 36 buffers make it the
# side the machine's memory traffic slows (by up to 30 % for seconds at a time), and one
# run at a time per core keeps its runs in cache and hardly moves.
BEST_OF_PAIR = {"grid/sequential_ddpg": 4, "grid/sequential_ppo": 4}


def measure_rounds(sides: dict, pairs: list, infos: dict, mode: str, rounds: int = 0):
    """Time the ``pairs`` (ours, theirs) whose sides are set up back to back in ``rounds``
    (else ``ROUNDS[mode]``; :func:`benchlib.alternate_pairs`); ``infos[name]`` gains each
    side's median rate, ``[min, max]`` and per-round rates; a pair's first side is timed
    alone where it is set up and none of its peers is. Returns ``(rates, ratios)``."""
    live = [(a, b) for a, b in pairs if sides.get(a) is not None and sides.get(b) is not None]
    live += [(a,) for a in dict.fromkeys(p[0] for p in pairs if sides.get(p[0]) is not None)
             if all(a not in q for q in live)]
    rounds = rounds or ROUNDS[mode]
    print(f"  {rounds} rounds of {', '.join('/'.join(p) for p in live)}", flush=True)
    rates, ratios = benchlib.alternate_pairs(sides, live, rounds, best_of=BEST_OF,
                                             best_of_pair=BEST_OF_PAIR)
    for name, values in rates.items():
        st = benchlib.rounds_stats(values)
        infos[name].update({"steps_per_second": st["median"], "spread": st["spread"],
                            "rounds": values})
    return rates, ratios


def _ddpg_rounds(cfg, ref: int, mode: str, res: dict) -> dict:
    """The DDPG grid at ``ref`` runs and its peers, each pair back to back in the same rounds."""
    from benchmarks.speed import peers

    sides, infos = {}, {}
    grids, info = grid_sides(cfg, ref, mode, full_buffer_too=True)
    for name, side in grids.items():
        sides[name], infos[name] = side, dict(info)
    sides["bare_update"], infos["bare_update"] = bare_side(cfg, ref, mode)
    sides["matmul_peak"], infos["matmul_peak"] = benchlib.matmul_peak_side(
        {"smoke": 256, "quick": 1024, "full": 2048}[mode])
    n_seq = {"smoke": 2, "quick": 4, "full": 8}[mode]
    steps = {"smoke": 50, "quick": 300, "full": 1500}[mode]
    sides["sequential_ddpg"], infos["sequential_ddpg"] = sequential_side(cfg, n_seq, mode)
    hidden = (16, 16) if mode == "smoke" else (64, 64)
    sides["python_loop_ddpg"], infos["python_loop_ddpg"] = _peer(peers.python_loop_group,
                                                                 hidden, steps)
    # rejax: the same runs, and per call the same env steps per run as one chunk of ours
    per_run = grids["grid"].C * grids["grid"].g.env.episode_steps
    if mode == "smoke":
        infos["rejax_td3"] = infos["sb3_ddpg"] = {"skipped": "not run in smoke mode"}
        sides["rejax_td3"] = sides["sb3_ddpg"] = None
    else:
        sides["rejax_td3"], infos["rejax_td3"] = _peer(peers.rejax_td3, ref, per_run)
        sides["sb3_ddpg"], infos["sb3_ddpg"] = _peer(peers.sb3_group, steps)
    pairs = [("grid", "sequential_ddpg"), ("grid", "python_loop_ddpg"), ("grid", "sb3_ddpg"),
             ("grid", "rejax_td3"), ("grid_full", "bare_update"), ("grid", "matmul_peak")]
    try:
        rounds = measure_rounds(sides, pairs, infos, mode)
    finally:
        for name in ("sb3_ddpg", "python_loop_ddpg"):
            if sides[name] is not None:
                sides[name].close()
    res["reference"]["ddpg"] = {k: infos[k] for k in grids}
    res["bare_update"], res["matmul_peak"] = infos["bare_update"], infos["matmul_peak"]
    for k in ("sequential_ddpg", "python_loop_ddpg", "rejax_td3", "sb3_ddpg"):
        res["peers"][k] = infos[k]
    return rounds


def _ppo_rounds(cfg, ref: int, mode: str, res: dict) -> dict:
    """The PPO grid at ``ref`` runs, one run at a time and rejax PPO, in the same rounds."""
    from benchmarks.speed import peers

    sides, infos = {}, {}
    grids, info = grid_sides(cfg, ref, mode)
    sides["grid"], infos["grid"] = grids["grid"], info
    sides["sequential_ppo"], infos["sequential_ppo"] = sequential_side(
        cfg, {"smoke": 2, "quick": 4, "full": 8}[mode], mode)
    updates = grids["grid"].C // cfg.ppo.n_envs  # one update per n_envs episodes
    sides["rejax_ppo"], infos["rejax_ppo"] = _peer(peers.rejax_ppo, ref, updates)
    rounds = measure_rounds(sides, [("grid", "sequential_ppo"), ("grid", "rejax_ppo")], infos,
                            mode)
    res["reference"]["ppo"] = {"grid": infos["grid"]}
    for k in ("sequential_ppo", "rejax_ppo"):
        res["peers"][k] = infos[k]
    return rounds


# headline key -> (rounds of, ours, theirs)
RATIOS = {"speedup_vs_sequential": ("ddpg", "grid", "sequential_ddpg"),
          "speedup_vs_python_loop": ("ddpg", "grid", "python_loop_ddpg"),
          "speedup_vs_sb3": ("ddpg", "grid", "sb3_ddpg"),
          "speedup_ddpg_vs_rejax_td3": ("ddpg", "grid", "rejax_td3"),
          "fraction_of_limit": ("ddpg", "grid_full", "bare_update"),
          "speedup_vs_rejax_ppo": ("ppo", "grid", "rejax_ppo"),
          "speedup_vs_sequential_ppo": ("ppo", "grid", "sequential_ppo")}


def put_ratios(res: dict) -> None:
    """Each :data:`RATIOS` key (median, rounds, spread) from ``res``'s per-round ratios."""
    for key, (algo, a, b) in RATIOS.items():
        benchlib.put_rounds(res, key, res["rounds_ratios"].get(algo, {}).get(f"{a}/{b}"))


def run(mode: str) -> dict:
    ref = reference_grid(mode)
    algos = {"ddpg": "smoke"} if mode == "smoke" else {"ddpg": "ddpg", "ppo": "ppo"}
    # quick: the two ends of the scaling table (each size is a compile of its own)
    sizes = {"smoke": (1, 4), "quick": (1, 36), "full": GRID_SIZES}[mode]
    res: dict = {"reference_runs": ref, "rounds": ROUNDS[mode], "ours": {}, "reference": {},
                 "peers": {}}
    rounds = {}
    for algo, config in algos.items():
        cfg = load_config(config)
        res["ours"][algo] = []
        for n in sizes:
            if n == ref:  # the reference size is timed in rounds with its peers
                rounds[algo] = (_ddpg_rounds if algo == "ddpg" else _ppo_rounds)(
                    cfg, ref, mode, res)
                r = dict(res["reference"][algo]["grid"])
            else:
                r = ours(cfg, n, mode, {"smoke": 1, "quick": 2, "full": 3}[mode])
            res["ours"][algo].append(r)
            print(f"ours {algo} {n} runs: {r['steps_per_second']:,.0f} steps/s"
                  f" (compile {r['compile_seconds']:.1f} s)", flush=True)
    if mode == "smoke":
        for k in ("sequential_ppo", "rejax_ppo"):
            res["peers"][k] = {"skipped": "not run in smoke mode"}
    res["rounds_rates"] = {algo: rates for algo, (rates, _) in rounds.items()}
    res["rounds_ratios"] = {algo: ratios for algo, (_, ratios) in rounds.items()}
    put_ratios(res)
    benchlib.put_rounds(res, "bare_update_limit_steps_per_s",
                        res["rounds_rates"]["ddpg"]["bare_update"])
    res["grid_full_buffer_steps_per_s"] = res["reference"]["ddpg"]["grid_full"][
        "steps_per_second"]
    for k, v in res["peers"].items():
        print(k, {a: b for a, b in v.items() if a not in ("note", "rounds")}, flush=True)
    print(f"bare DDPG update, {ref} agents: {res['bare_update_limit_steps_per_s']:,.0f}"
          f" updates/s; the grid runs at {res['fraction_of_limit']:.2f} of it", flush=True)
    res["table"] = table(res)
    return res


PEER_ROWS = {  # peer -> (label, learner, ratio key)
    "sequential_ddpg": ("(a) the same learner, one run at a time, jitted", "ddpg",
                        "speedup_vs_sequential"),
    "sequential_ppo": ("(a) the same learner, one run at a time, jitted", "ppo",
                       "speedup_vs_sequential_ppo"),
    "python_loop_ddpg": ("(b) per-step Python loop (original's style)", "ddpg",
                         "speedup_vs_python_loop"),
    "sb3_ddpg": ("(c) Stable-Baselines3 DDPG, torch CPU, one run", "ddpg", "speedup_vs_sb3"),
    "rejax_td3": ("(d) rejax TD3 as close to DDPG as it goes (a different algorithm),"
                  " vmapped over the same runs and devices", "ddpg",
                  "speedup_ddpg_vs_rejax_td3"),
    "rejax_ppo": ("(d) rejax PPO, vmapped over the same runs and devices", "ppo",
                  "speedup_vs_rejax_ppo")}


def table(res: dict) -> str:
    rows = []
    for algo, rs in res["ours"].items():
        base = rs[0]["steps_per_second"]
        for r in rs:
            rows.append([algo.upper(), str(r["runs"]), r["steps_per_second"],
                         benchlib.ratio(r["steps_per_second"], base),
                         f"{r['compile_seconds']:.1f}"])
    t1 = benchlib.md_table(["learner", "runs", "ours env steps/s (all runs)", "vs 1 run",
                            "compile s"], rows)
    ref = res["reference_runs"]
    rows = []
    for k, (label, algo, key) in PEER_ROWS.items():
        p = res["peers"].get(k, {})
        ours_ = res["reference"].get(algo, {}).get("grid", {})
        theirs = p.get("steps_per_second", p.get("skipped", "–"))
        rows.append([label, algo.upper(), theirs, ours_.get("steps_per_second"),
                     benchlib.fmt_rounds(res, key), p.get("note", "")])
    t2 = benchlib.md_table(["peer", "learner", "their env steps/s", f"ours ({ref} runs)",
                            "ours / theirs: median (min–max)", "differences"], rows)
    bare, full = res.get("bare_update"), res.get("grid_full_buffer_steps_per_s")
    t3 = "" if not (bare and full) else (
        f"\n\nCeiling: the bare vmapped DDPG update ({bare['runs']} agents, batch from a full"
        f" buffer, no env) runs at {bare['steps_per_second']:,.0f} agent-updates/s"
        f" (`bare_update_limit_steps_per_s`); the DDPG grid, its buffers marked full too,"
        f" runs at {full:,.0f} env steps/s: {benchlib.fmt_rounds(res, 'fraction_of_limit')}"
        f" of it (`fraction_of_limit`; the table's grid, early in training, samples from a"
        f" buffer of a few episodes).")
    note = (f"\n\nRatios: ours and each peer timed back to back in {res['rounds']} rounds after"
            f" a warm-up round, each side the best of {BEST_OF} turns"
            f" ({max(BEST_OF_PAIR.values())} against one run at a time; the order reversed"
            " every other round; JAX peers in this process, the Python loop and SB3 in one"
            " process per core, all at once), the median of the per-round ratios with their"
            " min–max; the rates are medians over the rounds and count every core's runs. The"
            " scaling table's other sizes are timed on their own.")
    return t1 + "\n\n" + t2 + t3 + note


if __name__ == "__main__":
    sys.exit(benchlib.main_for("sweep_throughput", "Sweep throughput", run))
