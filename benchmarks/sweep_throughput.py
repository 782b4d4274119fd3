"""(2) Sweep throughput (env steps/s including learning) vs grid size, and vs peers.

    python benchmarks/sweep_throughput.py [--quick | --smoke] [--out benchmarks/results]

Ours: the sweep's own program (``corerl_jax.sweep.compile_sweep``: jit of vmap over the
grid, sharded over the host devices, one per core) for DDPG and PPO on the CPU configs,
at 1, 4, 16, 36 and 64 runs; compile time apart; one chunk after a warm-up chunk,
median of repeats. Against, in the same process:

(a) ``sequential``: the same learner one run at a time (``jit(run_chunk)``, a loop over
    runs, compiled once);
(b) ``python_loop``: a per-step Python loop in the style of the original TF1 code (host
    dispatch every step: jitted actor and update, NumPy env and replay buffer);
(c) Stable-Baselines3 DDPG (PyTorch CPU) on our cartpole as a gymnasium env, the prior
    mixed in a wrapper; (d) rejax TD3 and PPO on our cartpole as a gymnax env, vmapped
    over seeds (``benchmarks/peers.py``).

The ``speedup_vs_*`` keys are ours (36-run grid) over theirs, measured in this run.
``bare_update_limit_steps_per_s`` is the ceiling of the DDPG grid (:func:`bare_update`,
the vmapped update alone) and ``fraction_of_limit`` the grid's env steps/s over it.
``--smoke`` runs the tiny test config (16-16 networks) at 1 and 4 runs, DDPG only, and
no third-party peer: it checks that the code runs, its numbers mean nothing.
"""

from __future__ import annotations

import sys

from corerl_jax.hostdevices import configure_host_devices

configure_host_devices([])  # one XLA device per core, as the sweep does (before jax)

import dataclasses  # noqa: E402
import math  # noqa: E402
import time  # noqa: E402

import benchlib  # noqa: E402
import numpy as np  # noqa: E402

CONFIGS = {"ddpg": "configs/cartpole_ddpg_cpu.yaml", "ppo": "configs/cartpole_ppo_cpu.yaml",
           "smoke": "tests/configs/tiny.yaml"}
GRID_SIZES = (1, 4, 16, 36, 64)
REFERENCE_GRID = 36  # the size the speedup_* keys are taken at (smoke: 4)


def reference_grid(mode: str) -> int:
    return 4 if mode == "smoke" else REFERENCE_GRID


def load_config(algo: str, **ddpg_changes):
    """The CPU config of ``algo`` (``"smoke"``: the tiny DDPG test config)."""
    from corerl_jax import config as config_lib

    cfg = config_lib.load(benchlib.ROOT / CONFIGS[algo])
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
                sweep_lib.to_devices(idx, prog.sharding), n_dev, n_pad)


def ours(cfg, n_runs: int, mode: str, repeats: int, full_buffer_too: bool = False) -> dict:
    """The sweep program on ``n_runs`` runs: compile seconds, env steps/s (median).

    The timed chunks follow a warm-up chunk from fresh states, so a DDPG buffer holds a
    few episodes: early training. ``full_buffer_too`` also times the same program from
    states whose buffers are marked full (``steps_per_second_full_buffer``), as late
    training and as :func:`bare_update`, which is what the grid is compared with.
    """
    import jax

    from corerl_jax import sweep as sweep_lib

    g = grid(cfg, n_runs)
    env, agent, prior, prog, hp, n_dev = g.env, g.agent, g.prior, g.prog, g.hp, g.n_dev
    C = chunk_episodes(agent, cfg.algo, mode)
    n_ep = np.int32(10_000)
    t0 = time.perf_counter()
    state = g.init_state()
    data = sweep_lib.to_devices(prog.env_data, prog.replicated)
    chunk = prog.chunk.lower(state, hp, prior, np.arange(C, dtype=np.int32), n_ep, data).compile()
    compile_s = time.perf_counter() - t0
    steps = n_runs * C * env.episode_steps  # padded runs are not counted

    def steps_per_second(state):
        times = []
        for r in range(repeats + 1):  # the first chunk fills the buffer: a warm-up, not timed
            eps = np.arange(r * C, (r + 1) * C, dtype=np.int32)
            t0 = time.perf_counter()
            state, m = chunk(state, hp, prior, eps, n_ep, data)
            jax.block_until_ready(m)
            times.append(time.perf_counter() - t0)
        return steps / benchlib.median(times[1:])

    out = {"runs": n_runs, "devices": n_dev, "chunk_episodes": C, "compile_seconds": compile_s,
           "steps_per_second": steps_per_second(state)}
    if full_buffer_too:
        out["steps_per_second_full_buffer"] = steps_per_second(g.init_state(full_buffer=True))
    return out


def bare_update(cfg, n_runs: int, mode: str, repeats: int) -> dict:
    """The ceiling of a DDPG grid: the vmapped update alone, sharded like the sweep.

    One DDPG gradient step per agent (critic and actor step, soft targets) on a batch
    sampled from a FULL buffer of the config's size, ``n_runs`` agents, no env, no prior,
    no mixing: what every env step of a training episode costs at least, since DDPG makes
    one update per step. ``steps_per_second`` counts agent updates; a grid that reached
    it would spend nothing on the env, acting, the prior or bookkeeping.
    """
    import jax
    import jax.numpy as jnp

    g = grid(cfg, n_runs)
    agent, prog, hp, n_dev = g.agent, g.prog, g.hp, g.n_dev
    state = g.init_state(full_buffer=True)
    K = {"smoke": 20, "quick": 200, "full": 500}[mode]  # updates per call

    def updates(ts, hp):
        def one(ts, key):
            ts, c_loss, _ = agent.learn(ts, hp, key, jnp.array(True))
            return ts, c_loss
        keys = jax.random.split(ts.key, K)
        return jax.lax.scan(one, ts, keys)

    fn = jax.jit(jax.vmap(updates), donate_argnums=0, out_shardings=prog.sharding)
    t0 = time.perf_counter()
    compiled = fn.lower(state, hp).compile()
    compile_s = time.perf_counter() - t0
    times = []
    for _ in range(repeats + 1):  # the first call is a warm-up
        t0 = time.perf_counter()
        state, loss = compiled(state, hp)
        jax.block_until_ready(loss)
        times.append(time.perf_counter() - t0)
    return {"runs": n_runs, "devices": n_dev, "updates_per_call": K,
            "compile_seconds": compile_s,
            "steps_per_second": n_runs * K / benchlib.median(times[1:])}


def sequential(cfg, n_runs: int, mode: str) -> dict:
    """(a) The same learner, one run at a time: a loop over runs, each a jitted call."""
    import jax

    from corerl_jax import grid as grid_lib
    from corerl_jax import sweep as sweep_lib

    env = sweep_lib.make_env(cfg)
    agent = sweep_lib.make_agent(cfg, env)
    prior = sweep_lib.make_prior(cfg, env)
    hp, idx = grid_inputs(cfg, n_runs)
    C = chunk_episodes(agent, cfg.algo, mode)
    n_ep = np.int32(10_000)
    init = jax.jit(lambda i, h: agent.init(grid_lib.run_key(0, i), h))
    chunk = jax.jit(agent.run_chunk)
    one = lambda x: x[0]  # noqa: E731
    t0 = time.perf_counter()
    s = init(idx[0], jax.tree.map(one, hp))
    jax.block_until_ready(chunk(s, jax.tree.map(one, hp), prior, np.arange(C, dtype=np.int32),
                                n_ep))
    compile_s = time.perf_counter() - t0  # (compile and one chunk)
    timed = 0.0
    for g in range(n_runs):  # per run: init, a warm-up chunk (buffer fill), a timed chunk
        h = jax.tree.map(lambda x, g=g: x[g], hp)
        s = init(idx[g], h)
        s, m = chunk(s, h, prior, np.arange(C, dtype=np.int32), n_ep)
        jax.block_until_ready(m)
        t0 = time.perf_counter()
        s, m = chunk(s, h, prior, np.arange(C, 2 * C, dtype=np.int32), n_ep)
        jax.block_until_ready(m)
        timed += time.perf_counter() - t0
    steps = n_runs * C * env.episode_steps
    return {"runs": n_runs, "chunk_episodes": C, "compile_seconds": compile_s,
            "steps_per_second": steps / timed,
            "note": "one run at a time on one device; the second chunk of each run timed"}


def python_loop(hidden, steps: int) -> dict:
    """(b) DDPG stepped from Python, as the original: host dispatch every env step."""
    import jax
    import jax.numpy as jnp
    import optax

    from corerl_jax.networks import Actor, Critic

    K, u_max = benchlib.prior_gain()
    env = benchlib.NumpyCartPole(seed=0)
    actor, critic = Actor(hidden=tuple(hidden), action_size=1), Critic(hidden=tuple(hidden))
    low, high = jnp.array([-10.0]), jnp.array([10.0])
    ka, kc = jax.random.split(jax.random.PRNGKey(0))
    pa = actor.init(ka, jnp.zeros(4), low, high)
    pc = critic.init(kc, jnp.zeros(4), jnp.zeros(1))
    tx_a, tx_c = optax.adam(1e-4), optax.adam(1e-3)
    state = (pa, pc, pa, pc, tx_a.init(pa), tx_c.init(pc))
    gamma, tau, lam = 0.99, 1e-3, 4.0

    @jax.jit
    def act(pa, obs):
        return actor.apply(pa, obs, low, high)

    @jax.jit
    def update(state, obs, u, r, nobs):
        pa, pc, ta, tc, oa, oc = state
        y = r + gamma * critic.apply(tc, nobs, actor.apply(ta, nobs, low, high))

        def c_loss(pc):
            return jnp.mean((critic.apply(pc, obs, u) - y) ** 2)

        g = jax.grad(c_loss)(pc)
        upd, oc = tx_c.update(g, oc, pc)
        pc = optax.apply_updates(pc, upd)
        g = jax.grad(lambda pa: -jnp.mean(critic.apply(pc, obs, actor.apply(pa, obs, low,
                                                                            high))))(pa)
        upd, oa = tx_a.update(g, oa, pa)
        pa = optax.apply_updates(pa, upd)
        soft = lambda n, o: optax.incremental_update(n, o, tau)  # noqa: E731
        return pa, pc, soft(pa, ta), soft(pc, tc), oa, oc

    cap, B = 100_000, 64
    buf = {"obs": np.zeros((cap, 4), np.float32), "u": np.zeros((cap, 1), np.float32),
           "r": np.zeros(cap, np.float32), "nobs": np.zeros((cap, 4), np.float32)}
    rng = np.random.default_rng(0)
    n = 0
    ou = np.zeros(1)

    def step_once(x):
        nonlocal n, state, ou
        u_rl = np.asarray(act(state[0], x)) + ou
        ou = ou + 0.15 * (0 - ou) * 0.01 + 0.3 * np.sqrt(0.01) * rng.standard_normal(1)
        u_prior = np.clip(K @ x, -u_max, u_max)
        u = np.clip((u_rl + lam * u_prior) / (1 + lam), -10, 10)
        nx, r, trunc = env.step(float(u[0]))
        i = n % cap
        buf["obs"][i], buf["u"][i], buf["r"][i], buf["nobs"][i] = x, u_rl, r, nx
        n += 1
        if n >= B:
            j = rng.integers(0, min(n, cap), B)
            state = update(state, buf["obs"][j], buf["u"][j], buf["r"][j], buf["nobs"][j])
        return env.reset() if trunc else nx

    x = env.reset()
    for _ in range(2 * B):  # compile and fill a batch
        x = step_once(x)
    jax.block_until_ready(state)
    t0 = time.perf_counter()
    for _ in range(steps):
        x = step_once(x)
    jax.block_until_ready(state)
    return {"steps_per_second": steps / (time.perf_counter() - t0), "steps": steps,
            "note": "one run; jitted actor and update, NumPy env and buffer"}


def _peer(fn, *args) -> dict:
    try:
        return fn(*args)
    except benchlib.Skipped as e:
        print(f"skipped: {e}", flush=True)
        return {"skipped": str(e)}
    except Exception as e:  # a peer that fails is reported, not dropped
        print(f"failed: {type(e).__name__}: {e}", flush=True)
        return {"skipped": f"failed: {type(e).__name__}: {e}"}


def run(mode: str) -> dict:
    import peers

    repeats = {"smoke": 1, "quick": 2, "full": 3}[mode]
    ref = reference_grid(mode)
    algos = {"ddpg": "smoke"} if mode == "smoke" else {"ddpg": "ddpg", "ppo": "ppo"}
    sizes = {"smoke": (1, 4), "quick": (1, 4, 16, 36), "full": GRID_SIZES}[mode]
    res: dict = {"reference_runs": ref, "ours": {}, "peers": {}}

    def at(algo):
        rs = [r["steps_per_second"] for r in res["ours"].get(algo, []) if r["runs"] == ref]
        return rs[0] if rs else None

    for algo, config in algos.items():
        cfg = load_config(config)
        res["ours"][algo] = []
        for n in sizes:
            r = ours(cfg, n, mode, repeats, full_buffer_too=algo == "ddpg" and n == ref)
            res["ours"][algo].append(r)
            print(f"ours {algo} {n} runs: {r['steps_per_second']:,.0f} steps/s"
                  f" (compile {r['compile_seconds']:.1f} s)", flush=True)
            if algo == "ddpg" and n == ref:
                # the grid's own ceiling, timed right after it: timed minutes later (after
                # PPO), this machine's drift once moved the ratio by 40 %
                res["bare_update"] = bare_update(cfg, ref, mode, repeats)
    res["bare_update_limit_steps_per_s"] = res["bare_update"]["steps_per_second"]
    # both sample their batches from full buffers, as late in training
    full = [r.get("steps_per_second_full_buffer") for r in res["ours"]["ddpg"]
            if r["runs"] == ref]
    res["grid_full_buffer_steps_per_s"] = full[0] if full else None
    res["fraction_of_limit"] = benchlib.ratio(res["grid_full_buffer_steps_per_s"],
                                              res["bare_update_limit_steps_per_s"])
    print(f"bare DDPG update, {ref} agents: {res['bare_update_limit_steps_per_s']:,.0f}"
          f" updates/s; the grid runs at {res['fraction_of_limit']:.2f} of it", flush=True)
    n_seq = {"smoke": 2, "quick": 4, "full": 8}[mode]
    steps = {"smoke": 50, "quick": 300, "full": 1500}[mode]
    peer = res["peers"]
    peer["sequential_ddpg"] = sequential(load_config(algos["ddpg"]), n_seq, mode)
    hidden = (16, 16) if mode == "smoke" else (64, 64)
    peer["python_loop_ddpg"] = python_loop(hidden, steps)
    if mode == "smoke":
        for k in ("sequential_ppo", "sb3_ddpg", "rejax_td3", "rejax_ppo"):
            peer[k] = {"skipped": "not run in smoke mode"}
    else:
        peer["sequential_ppo"] = sequential(load_config("ppo"), n_seq, mode)
        peer["sb3_ddpg"] = _peer(peers.sb3_ddpg, steps)
        peer["rejax_td3"] = _peer(peers.rejax_td3, ref, 1000 if mode == "quick" else 3000)
        peer["rejax_ppo"] = _peer(peers.rejax_ppo, ref, 2 if mode == "quick" else 4)
    for k, v in peer.items():
        print(k, {a: b for a, b in v.items() if a != "note"}, flush=True)

    def theirs(name):
        return peer[name].get("steps_per_second")

    res["speedup_vs_sequential"] = benchlib.ratio(at("ddpg"), theirs("sequential_ddpg"))
    res["speedup_vs_sequential_ppo"] = benchlib.ratio(at("ppo"), theirs("sequential_ppo"))
    res["speedup_vs_python_loop"] = benchlib.ratio(at("ddpg"), theirs("python_loop_ddpg"))
    res["speedup_vs_sb3"] = benchlib.ratio(at("ddpg"), theirs("sb3_ddpg"))
    res["speedup_vs_rejax_td3"] = benchlib.ratio(at("ddpg"), theirs("rejax_td3"))
    res["speedup_vs_rejax_ppo"] = benchlib.ratio(at("ppo"), theirs("rejax_ppo"))
    res["table"] = table(res)
    return res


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
    names = {"sequential_ddpg": ("(a) one run at a time, jitted", "ddpg", "speedup_vs_sequential"),
             "sequential_ppo": ("(a) one run at a time, jitted", "ppo",
                                "speedup_vs_sequential_ppo"),
             "python_loop_ddpg": ("(b) per-step Python loop (original's style)", "ddpg",
                                  "speedup_vs_python_loop"),
             "sb3_ddpg": ("(c) Stable-Baselines3 DDPG, torch CPU", "ddpg", "speedup_vs_sb3"),
             "rejax_td3": ("(d) rejax TD3, vmapped over 36 seeds", "ddpg", "speedup_vs_rejax_td3"),
             "rejax_ppo": ("(d) rejax PPO, vmapped over 36 seeds", "ppo", "speedup_vs_rejax_ppo")}
    rows = []
    for k, (label, algo, key) in names.items():
        p = res["peers"].get(k, {})
        ref = [r["steps_per_second"] for r in res["ours"].get(algo, [])
               if r["runs"] == res["reference_runs"]]
        rows.append([label, algo.upper(), p.get("steps_per_second", p.get("skipped", "–")),
                     ref[0] if ref else None, res.get(key)])
    t2 = benchlib.md_table(["peer", "learner", "their env steps/s",
                            f"ours ({res['reference_runs']} runs)", "ours / theirs"], rows)
    bare, full = res.get("bare_update"), res.get("grid_full_buffer_steps_per_s")
    t3 = "" if not (bare and full) else (
        f"\n\nCeiling: the bare vmapped DDPG update ({bare['runs']} agents, batch from a full"
        f" buffer, no env) runs at {bare['steps_per_second']:,.0f} agent-updates/s"
        f" (`bare_update_limit_steps_per_s`); the DDPG grid, its buffers marked full too,"
        f" runs at {full:,.0f} env steps/s, {res['fraction_of_limit']:.2f} of it"
        f" (`fraction_of_limit`; the table's grid, early in training, samples from a"
        f" buffer of a few episodes).")
    return t1 + "\n\n" + t2 + t3


if __name__ == "__main__":
    sys.exit(benchlib.main_for("sweep_throughput", "Sweep throughput", run))
