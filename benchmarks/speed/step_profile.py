"""Where a DDPG training step's time goes: env, prior, actor, mixing, buffer, update.

    python benchmarks/speed/step_profile.py [--quick | --smoke] [--out benchmarks/results]

Each part of one training step (``corerl_jax.learners.ddpg.DDPG._rollout``) is timed by
itself: the same code, vmapped over the 36-run grid of ``configs/cartpole_ddpg_cpu.yaml``,
sharded over the host devices like the sweep, scanned over K steps, compiled apart and
timed after a warm-up. The whole step (a training chunk of the sweep's own program) is
timed too, so the parts' sum can be set against it: XLA fuses parts inside the real step,
so the sum is an upper bound of their cost there, and the gap is what the step adds
(episode accumulators, probes, the eval and prior rollouts of the chunk).
``--smoke`` runs the tiny test config at 4 runs: its numbers mean nothing.
"""

from __future__ import annotations

import sys
from pathlib import Path

if __name__ == "__main__":  # run as a file: import `benchmarks` from the repo root
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from corerl_jax.runtime.hostdevices import configure_host_devices

configure_host_devices([])  # one XLA device per core, as the sweep does (before jax)

import time  # noqa: E402

from benchmarks.speed import benchlib, sweep_throughput  # noqa: E402


def _time(fn, args, repeats: int) -> tuple[float, float]:
    """(compile seconds, median seconds per call after a warm-up call)."""
    import jax

    t0 = time.perf_counter()
    compiled = fn.lower(*args).compile()
    compile_s = time.perf_counter() - t0
    times = []
    for _ in range(repeats + 1):
        t0 = time.perf_counter()
        jax.block_until_ready(compiled(*args))
        times.append(time.perf_counter() - t0)
    return compile_s, benchlib.median(times[1:])


def parts(agent, prior):
    """``name -> f(ts, hp, key, obs) -> pytree``: one step's parts, one agent."""
    import jax
    import jax.numpy as jnp

    from corerl_jax.learners import replay
    from corerl_jax.mixing import mix, step_lambda

    env = agent.env
    es0 = env.reset_to(env.sample_initial_state(jax.random.PRNGKey(0)))
    act = jnp.zeros(env.action_size, jnp.float32)

    def env_step(ts, hp, key, obs):  # the cartpole's physical state is its observation
        return env.step(es0.replace(pipeline_state=obs, obs=obs), act).obs

    def prior_action(ts, hp, key, obs):
        return prior(obs)

    def actor(ts, hp, key, obs):
        return agent.policy(ts.actor, obs)

    def td_and_mixing(ts, hp, key, obs):
        td = agent.td_error(ts, hp, obs, obs * 0.9, jnp.float32(1.0))
        lam, _, _ = step_lambda(hp.mixing, ts.lam, td, 1, 0, True,
                                agent.config.mixing.lam_schedule)
        return jnp.clip(mix(act + 0.1, act, lam), agent.low, agent.high)

    def buffer_add(ts, hp, key, obs):
        z = jnp.zeros((), jnp.float32)
        tr = replay.Transition(obs, act, act, act, z, obs, z, z)
        return replay.add(ts.buffer, tr, jnp.array(True)).ptr

    def buffer_sample(ts, hp, key, obs):
        return replay.sample(ts.buffer, key, agent.config.batch_size).reward

    def update(ts, hp, key, obs):  # includes its own sample
        new = agent.learn(ts, hp, key, jnp.array(True))[0]
        # every updated network and optimiser state, so that none of it is dead code
        return (new.actor, new.critic, new.target_actor, new.target_critic, new.actor_opt,
                new.critic_opt)

    return {"env step": env_step, "prior": prior_action, "actor forward": actor,
            "TD error + lambda + mix": td_and_mixing, "buffer add": buffer_add,
            "buffer sample (batch)": buffer_sample, "DDPG update (with its sample)": update}


def run(mode: str) -> dict:
    import jax
    import jax.numpy as jnp

    from corerl_jax import sweep as sweep_lib

    cfg = sweep_throughput.load_config("smoke" if mode == "smoke" else "ddpg")
    n_runs = 4 if mode == "smoke" else sweep_throughput.REFERENCE_GRID
    K = {"smoke": 10, "quick": 200, "full": 500}[mode]
    repeats = {"smoke": 1, "quick": 3, "full": 5}[mode]
    g = sweep_throughput.grid(cfg, n_runs)
    env, agent, prog, hp = g.env, g.agent, g.prog, g.hp
    prior = sweep_lib.make_prior(cfg, env)  # on the host: the parts close over it
    state = g.init_state(full_buffer=True)
    obs0 = jnp.zeros((g.n_pad, env.observation_size), jnp.float32) + 0.01

    rows, res = [], {"runs": n_runs, "steps_per_call": K, "parts": {}}
    for name, f in parts(agent, prior).items():
        def scanned(ts, hp, obs, f=f):
            def body(carry, key):
                out = f(ts, hp, key, obs + carry)
                # feed a scalar of EVERY output back: nothing is dead code, and no step can
                # be hoisted out of the loop
                total = sum(jnp.sum(jnp.asarray(x, jnp.float32)) for x in jax.tree.leaves(out))
                return carry + 1e-9 * total, None
            return jax.lax.scan(body, jnp.float32(0.0), jax.random.split(ts.key, K))[0]

        fn = jax.jit(jax.vmap(scanned), out_shardings=prog.sharding)
        compile_s, sec = _time(fn, (state, hp, sweep_lib.to_devices(obs0, prog.sharding)),
                               repeats)
        us = 1e6 * sec / (K * n_runs)
        res["parts"][name] = {"us_per_agent_step": us, "compile_seconds": compile_s}
        print(f"{name}: {us:.2f} us per agent-step", flush=True)
    whole = sweep_throughput.ours(cfg, n_runs, mode, repeats)
    res["whole_step_us"] = 1e6 / whole["steps_per_second"]
    total = sum(p["us_per_agent_step"] for p in res["parts"].values())
    for name, p in res["parts"].items():
        rows.append([name, p["us_per_agent_step"], p["us_per_agent_step"] / res["whole_step_us"]])
    rows.append(["sum of the parts", total, total / res["whole_step_us"]])
    rows.append(["whole training step (the sweep's chunk, per env step)", res["whole_step_us"],
                 1.0])
    res["load_1min"] = __import__("os").getloadavg()[0]
    res["table"] = benchlib.md_table(["part (vmapped over the grid)", "us per agent-step",
                                      "share of the whole step"], rows)
    return res


if __name__ == "__main__":
    sys.exit(benchlib.main_for("step_profile", "Where a DDPG step's time goes", run))
