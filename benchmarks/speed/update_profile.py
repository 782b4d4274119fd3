"""(2f) Where a TD3 and a SAC grid step's time goes, ours and rejax's: the bare update.

    python benchmarks/speed/update_profile.py [--quick | --smoke] [--out benchmarks/results]

For each of TD3 and SAC, on the same 36 runs, 64-64 ReLU networks, batch 64 and
settings as ``same_algorithm.py``'s headline (``LIKE_PEERS``), five sides, timed back
to back in pairs in rounds (``sweep_throughput.measure_rounds``, each ratio the median
of its per-round ratios):

* ``<algo>_grid`` / ``<algo>_grid_full``: our sweep program's env steps/s, from fresh
  states (early training, as ``same_algorithm.py``) and from full buffers;
* ``<algo>_bare``: our vmapped update alone from a full buffer
  (``sweep_throughput.bare_side``, as DDPG's ``fraction_of_limit``), updates/s;
* ``rejax_<algo>``: rejax's ``train`` (env steps/s, as ``same_algorithm.py``);
* ``rejax_<algo>_bare``: the update part of rejax's ``train_iteration`` alone (its
  sample, critic / actor / temperature steps and target updates; no env step, no buffer
  write) from a buffer marked full, updates/s (one update per env step on both sides);

and the batch sampling alone (``sample_ours``: with replacement from our 1e5 buffer;
``sample_rejax``: rejax's ``ReplayBuffer.sample``, without replacement from its 1e4),
batches/s. A grid's rate over its bare update is the share of its step the update is;
ours' bare update over rejax's says whether our lead is in the update. Compile seconds
apart; the 1-minute load average before and after. ``--smoke``: the tiny test configs at
4 runs, no rejax: it checks the code, its numbers mean nothing.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

if __name__ == "__main__":  # run as a file: import `benchmarks` from the repo root
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from corerl_jax.runtime.hostdevices import configure_host_devices

configure_host_devices([])  # one XLA device per core, as the sweep does (before jax)

import os  # noqa: E402

from benchmarks.speed import benchlib  # noqa: E402
from benchmarks.speed import same_algorithm as sa  # noqa: E402
from benchmarks.speed import sweep_throughput as st  # noqa: E402

K = {"smoke": 20, "quick": 200, "full": 500}  # updates (or batches) per call and run
ROUNDS = {"smoke": 3, "quick": 3, "full": 7}
# ratio key -> (ours, theirs), per algo ({a}: td3 or sac)
RATIOS = {"fraction_of_limit_{a}": ("{a}_grid_full", "{a}_bare"),
          "rejax_fraction_of_limit_{a}": ("rejax_{a}", "rejax_{a}_bare"),
          "bare_update_vs_rejax_{a}": ("{a}_bare", "rejax_{a}_bare"),
          "speedup_vs_rejax_{a}": ("{a}_grid", "rejax_{a}")}
SAMPLE_RATIO = ("sample_vs_rejax", ("sample_ours", "sample_rejax"))


def _split_over_devices(n: int):
    import jax
    import numpy as np
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    n_dev = max(d for d in range(1, len(jax.devices()) + 1) if n % d == 0)
    return n_dev, NamedSharding(Mesh(np.asarray(jax.devices()[:n_dev]), ("seed",)),
                                PartitionSpec("seed"))


def _scan_side(body, state, n: int, k: int, per: int, sharding, what: str):
    """``(side, info)``: ``jit(vmap(scan of k body steps))`` over ``n`` states, the state
    donated and carried from call to call; the side returns ``n * k * per`` units/s
    (``body(state) -> (state, out)`` does ``per`` units)."""
    import jax

    def steps(s):
        return jax.lax.scan(lambda s, _: body(s), s, None, k)

    fn = jax.jit(jax.vmap(steps), donate_argnums=0, out_shardings=sharding)
    t0 = time.perf_counter()
    compiled = fn.lower(state).compile()
    info = {"runs": n, "per_call": k * per, "what": what,
            "compile_seconds": time.perf_counter() - t0}
    box = [state]

    def call():
        box[0], out = compiled(box[0])
        jax.block_until_ready(out)

    call()  # warm-up
    return benchlib.rate(call, n * k * per), info


def rejax_state(algo, n: int, sharding):
    """rejax's vmapped train states of ``n`` seeds, their buffers marked full and their
    step counts past ``fill_buffer`` (so every update runs, as late in training)."""
    import jax
    import jax.numpy as jnp

    keys = jax.random.split(jax.random.PRNGKey(0), n)

    def full(key):
        ts = algo.init_state(key)
        return ts.replace(replay_buffer=ts.replay_buffer.replace(full=jnp.array(True)),
                          global_step=ts.global_step + algo.buffer_size)

    return jax.jit(jax.vmap(full), out_shardings=sharding)(keys)


def rejax_update(algo, name: str):
    """``(body, updates)``: one train iteration of rejax's ``algo`` less its env steps and
    buffer writes, a body for :func:`_scan_side`, and the updates it makes: TD3
    ``policy_delay`` (sample, critic step) then the actor step on the last batch and the
    target updates (``train_policy``); SAC a sample, its ``update`` (actor, critics,
    temperature) and the target update."""
    import jax

    if algo.normalize_observations or algo.normalize_rewards or algo.num_epochs != 1:
        raise ValueError("rejax_update: expects no normalisation and num_epochs 1 (the"
                         " peers' settings)")
    delay = algo.policy_delay if name == "td3" else 1

    def sample(ts):
        rng, k = jax.random.split(ts.rng)
        return ts.replace(rng=rng), ts.replay_buffer.sample(algo.batch_size, k)

    def body(ts):
        old = ts.global_step
        if name == "td3":
            mb = None
            for _ in range(delay):  # train_critic's update part, policy_delay times
                ts, mb = sample(ts)
                ts = algo.update_critic(ts, mb)
            ts = ts.replace(global_step=old + delay)
            ts = algo.train_policy(ts, jax.tree.map(lambda x: x[None], mb), old)
            return ts, ts.critic_ts.step
        ts, mb = sample(ts)
        ts = algo.update(ts, mb).replace(global_step=old + 1)
        ts = ts.replace(critic_target_params=algo.maybe_update_target_params(
            ts.critic_ts.params, ts.critic_target_params, ts.global_step, old))
        return ts, ts.critic_ts.step

    return body, delay


def _sample_body(draw):
    """A :func:`_scan_side` body that draws one batch a step from ``(buffer, key)`` and
    keeps a sum of it (so that the draw is not optimised away)."""
    import jax
    import jax.numpy as jnp

    def body(s):
        buf, key, acc = s
        key, k = jax.random.split(key)
        batch = draw(buf, k)
        acc = acc + sum(jnp.sum(x.astype(jnp.float32)) for x in jax.tree.leaves(batch))
        return (buf, key, acc), acc

    return body


def ours_sample_side(cfg, n: int, mode: str):
    """Our ``replay.sample`` (with replacement) from full buffers of ``n`` runs."""
    import jax
    import jax.numpy as jnp

    from corerl_jax.learners import replay

    g = st.grid(cfg, n)
    bs = g.agent.config.batch_size
    buf = g.init_state(full_buffer=True).buffer
    state = (buf, jax.random.split(jax.random.PRNGKey(1), g.n_pad), jnp.zeros(g.n_pad))
    side, info = _scan_side(_sample_body(lambda b, k: replay.sample(b, k, bs)), state,
                            g.n_pad, K[mode], 1, g.prog.sharding, "batches")
    return side, {**info, "buffer": g.agent.config.buffer_size, "batch": bs,
                  "replacement": True}


def rejax_sides(name: str, n: int, per_run: int, mode: str) -> tuple[dict, dict]:
    """rejax's ``train`` side (``same_algorithm.py``'s), its bare update and, for TD3, its
    batch sampling alone; ``(sides, infos)``."""
    import jax.numpy as jnp

    from benchmarks.speed import peers

    full = {"td3": lambda: peers.rejax_td3(n, per_run, 2),
            "sac": lambda: peers.rejax_sac(n, per_run)}[name]
    algo = (peers.rejax_td3_algo(per_run, 2) if name == "td3"
            else peers.rejax_sac_algo(per_run))
    n_dev, split = _split_over_devices(n)
    sides, infos = {}, {}
    sides[f"rejax_{name}"], infos[f"rejax_{name}"] = full()
    body, per = rejax_update(algo, name)
    side, info = _scan_side(body, rejax_state(algo, n, split), n, K[mode] // per, per, split,
                            "updates")
    sides[f"rejax_{name}_bare"], infos[f"rejax_{name}_bare"] = side, {**info, "devices": n_dev}
    if name == "td3":
        ts = rejax_state(algo, n, split)
        state = (ts.replay_buffer, ts.rng, jnp.zeros(n))
        side, info = _scan_side(_sample_body(lambda b, k: b.sample(algo.batch_size, k)),
                                state, n, K[mode], 1, split, "batches")
        sides["sample_rejax"] = side
        infos["sample_rejax"] = {**info, "buffer": algo.buffer_size,
                                 "batch": algo.batch_size, "replacement": False}
    return sides, infos


def _try_rejax(name: str, n: int, per_run: int, mode: str) -> tuple[dict, dict]:
    names = [f"rejax_{name}", f"rejax_{name}_bare"] + (["sample_rejax"] if name == "td3" else [])
    why = "not run in smoke mode" if mode == "smoke" else None
    if why is None:
        try:
            return rejax_sides(name, n, per_run, mode)
        except benchlib.Skipped as e:
            why = str(e)
        except Exception as e:  # a peer that fails is reported, not dropped
            why = f"failed: {type(e).__name__}: {e}"
    print(f"rejax {name}: {why}", flush=True)
    return dict.fromkeys(names), {k: {"skipped": why} for k in names}


def run(mode: str) -> dict:
    ref = st.reference_grid(mode)
    load_start = os.getloadavg()[0]
    sides, infos, pairs = {}, {}, []
    for a in ("td3", "sac"):
        cfg = sa.our_configs(mode)[f"{a}_grid"][1]  # the configs with sa.LIKE_PEERS
        grids, info = st.grid_sides(cfg, ref, mode, full_buffer_too=True)
        for k, side in grids.items():
            sides[f"{a}_{k}"], infos[f"{a}_{k}"] = side, {**info, "algo": a}
        sides[f"{a}_bare"], infos[f"{a}_bare"] = st.bare_side(cfg, ref, mode)
        if a == "td3":
            sides["sample_ours"], infos["sample_ours"] = ours_sample_side(cfg, ref, mode)
        per_run = grids["grid"].C * grids["grid"].g.env.episode_steps
        peer, peer_infos = _try_rejax(a, ref, per_run, mode)
        sides.update(peer)
        infos.update(peer_infos)
        pairs += [tuple(s.format(a=a) for s in p) for p in RATIOS.values()]
        print(f"{a}: sides set up (compile s: " + ", ".join(
            f"{k} {v['compile_seconds']:.1f}" for k, v in infos.items()
            if k.startswith((a, f"rejax_{a}")) and "compile_seconds" in v) + ")", flush=True)
    pairs.append(SAMPLE_RATIO[1])
    rates, ratios = st.measure_rounds(sides, pairs, infos, mode, ROUNDS[mode])
    res = {"reference_runs": ref, "rounds": ROUNDS[mode], "updates_per_call": K[mode],
           "load_1min_before": load_start, "load_1min_after": os.getloadavg()[0],
           "sides": infos, "rounds_rates": rates, "rounds_ratios": ratios}
    keys = {k.format(a=a): tuple(s.format(a=a) for s in p) for a in ("td3", "sac")
            for k, p in RATIOS.items()}
    keys[SAMPLE_RATIO[0]] = SAMPLE_RATIO[1]
    for key, (x, y) in keys.items():
        benchlib.put_rounds(res, key, ratios.get(f"{x}/{y}"))
        print(f"{key}: {benchlib.fmt_rounds(res, key)}", flush=True)
    res["table"] = table(res)
    return res


ROWS = [("{a}_grid", "our grid from fresh states (early training)", "env steps/s"),
        ("{a}_grid_full", "our grid from full buffers", "env steps/s"),
        ("{a}_bare", "our bare vmapped update, full buffer", "updates/s"),
        ("rejax_{a}", "rejax's train", "env steps/s"),
        ("rejax_{a}_bare", "rejax's bare vmapped update, full buffer", "updates/s")]


def table(res: dict) -> str:
    s = res["sides"]
    rate = lambda k: benchlib.fmt(s[k].get("steps_per_second")) if k in s else "–"  # noqa: E731
    comp = lambda k: benchlib.fmt(s[k].get("compile_seconds"), 1)  # noqa: E731
    rows = [[a.upper(), what, rate(k.format(a=a)), unit, comp(k.format(a=a)),
             s[k.format(a=a)].get("skipped", "")] for a in ("td3", "sac") for k, what, unit in ROWS]
    rows += [["–", f"batch sampling, {who}, buffer {s[k].get('buffer', '–')}", rate(k),
              "batches/s", comp(k), s[k].get("skipped", "")] for k, who in
             (("sample_ours", "ours (with replacement)"),
              ("sample_rejax", "rejax (without replacement)"))]
    t1 = benchlib.md_table(["learner", "side", "rate (median of the rounds)", "unit",
                            "compile s", "skipped"], rows)
    keys = [k for k in res if k.endswith("_rounds") and k[:-7] in res]
    t2 = benchlib.md_table(["ratio", "median (min–max)"],
                           [[f"`{k[:-7]}`", benchlib.fmt_rounds(res, k[:-7])] for k in keys])
    return (t1 + "\n\n" + t2 + f"\n\nRates count all {res['reference_runs']} runs; each ratio"
            f" from the two sides timed back to back in {res['rounds']} rounds after a warm-up"
            f" round, each the best of {st.BEST_OF} turns. `fraction_of_limit_*`: our full-buffer"
            " grid's env steps/s over our bare update's updates/s (one update per env step);"
            " `rejax_fraction_of_limit_*`: the same for rejax; `bare_update_vs_rejax_*`: ours"
            " over rejax's update; `sample_vs_rejax`: our batches/s over rejax's. 1-minute load"
            f" average {res['load_1min_before']:.1f} before, {res['load_1min_after']:.1f} after.")


if __name__ == "__main__":
    sys.exit(benchlib.main_for("update_profile", "Where a TD3 and SAC step's time goes, ours"
                               " and rejax's", run))
