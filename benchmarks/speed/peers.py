"""Peer implementations on OUR cartpole, for ``sweep_throughput.py`` (2b-2d) and
``env_throughput.py``, as sides for :func:`benchlib.alternate_pairs`: each is set up and
warmed up once, then every call times one more measurement, so that ours and theirs
alternate in rounds. A peer that runs one run per process runs as a
:class:`benchlib.WorkerGroup`, one process per core (``python benchmarks/speed/peers.py NAME
ARGS``), so that it has the cores our grid has.

* The per-step Python-loop DDPG (:func:`python_loop_ddpg`), in the original's style.
* One NumPy cartpole in a Python loop (:func:`numpy_loop`).
* Stable-Baselines3 DDPG (PyTorch, CPU, one thread), one worker process per core
  (:func:`sb3_group`, ``python benchmarks/speed/peers.py sb3 STEPS``): the cartpole as a
  gymnasium env (NumPy port of ``envs_jax.cartpole``), the H-infinity prior mixed in a
  wrapper with a fixed lambda; 64-64 ReLU networks, batch 64, buffer 1e5, one gradient
  step per env step, OU noise (SB3's critic takes the action at its first layer, ours at
  the second).
* rejax TD3 and PPO: the cartpole as a gymnax env (``envs_jax.cartpole.dynamics`` with
  the prior mixed in ``step_env``), wrapped to return ``done = terminated | truncated``
  (rejax 0.1.3 expects gymnax's old 5-tuple), vmapped over seeds; evaluation replaced by
  a no-op so that training alone is timed, each call continuing from the last call's
  state, the seeds split over the host devices as our runs are. TD3 with policy delay 1
  (actor and targets every step, as DDPG; its two critics stay: its loss needs both),
  64-64 (its fixed size), ReLU, batch 64, one update per env step. PPO: 10 envs x 96
  steps per update, 30 minibatches of 32, 10 epochs (ours: 10 x 100, 31 of 32, 10).

Each raises :class:`benchlib.Skipped` when its package is missing.
"""

from __future__ import annotations

import subprocess
import sys
import time
from pathlib import Path

if __name__ == "__main__":  # run as a file: import `benchmarks` from the repo root
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import numpy as np

from benchmarks import common
from benchmarks.speed import benchlib

LAM = 4.0  # a fixed mixing weight (the throughput does not depend on it)
SBX_HINT = (f"pip install sbx-rl (with torch and stable-baselines3), or name an interpreter"
            f" that has it with --peer-python or ${benchlib.PEER_PYTHON}")


def gym_cartpole(K: np.ndarray, u_max: float):
    """Our cartpole (NumPy port) as a gymnasium env, the prior ``clip(K s, ±u_max)`` mixed
    in at :data:`LAM` by a wrapper (the agent sees u_rl); for SB3 and SBX."""
    gym = benchlib.need("gymnasium")

    class CartPole(gym.Env):
        """Our cartpole (NumPy port), 100-step episodes ended by truncation."""

        observation_space = gym.spaces.Box(-np.inf, np.inf, (4,), np.float32)
        action_space = gym.spaces.Box(-10.0, 10.0, (1,), np.float32)

        def __init__(self):
            self.env = benchlib.NumpyCartPole()

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            if seed is not None:
                self.env.rng = np.random.default_rng(seed)
            return self.env.reset(), {}

        def step(self, action):
            x, r, trunc = self.env.step(float(np.asarray(action).reshape(-1)[0]))
            return x, r, False, trunc, {}

    class MixWithPrior(gym.Wrapper):
        """Executes ``clip((u_rl + lam u_prior(s)) / (1 + lam))``; the agent sees u_rl."""

        def reset(self, **kw):
            obs, info = self.env.reset(**kw)
            self.obs = obs
            return obs, info

        def step(self, action):
            u_prior = np.clip(K @ self.obs, -u_max, u_max)
            u = np.clip((np.asarray(action) + LAM * u_prior) / (1 + LAM), -10, 10)
            obs, r, term, trunc, info = self.env.step(u.astype(np.float32))
            self.obs = obs
            return obs, r, term, trunc, info

    return MixWithPrior(CartPole())


def _learn_side(model, steps: int):
    """A side timing ``steps`` more env steps of an SB3-style ``model`` (steps/s)."""
    def measure() -> float:
        t0 = time.perf_counter()
        model.learn(steps, reset_num_timesteps=False)
        return steps / (time.perf_counter() - t0)

    return measure


def sb3_ddpg(steps: int):
    """SB3 DDPG set up and warmed up: a callable timing ``steps`` more env steps (steps/s)."""
    sb3 = benchlib.need("stable_baselines3", "stable-baselines3")
    torch = benchlib.need("torch")
    from stable_baselines3.common.noise import OrnsteinUhlenbeckActionNoise

    # One torch thread: measured on the 2-core machine, 2 threads (torch's default) ran
    # these tiny networks 20x slower (2.6 vs 57 steps/s) with other work running.
    torch.set_num_threads(1)
    torch.manual_seed(0)
    noise = OrnsteinUhlenbeckActionNoise(np.zeros(1), 0.3 * np.ones(1), theta=0.15, dt=1e-2)
    model = sb3.DDPG("MlpPolicy", gym_cartpole(*benchlib.prior_gain()), learning_rate=1e-3,
                     buffer_size=100_000, learning_starts=64, batch_size=64, tau=1e-3,
                     gamma=0.99, train_freq=1, gradient_steps=1, action_noise=noise,
                     policy_kwargs={"net_arch": [64, 64]}, device="cpu", seed=0, verbose=0)
    model.learn(200)  # warm-up: set-up, buffer fill, first updates
    return _learn_side(model, steps)


def sbx_td3(steps: int, gain: str):
    """SBX TD3 (JAX) set up and warmed up: a callable timing ``steps`` more env steps.

    ``configs/cartpole_td3_cpu.yaml``'s TD3: 64-64 ReLU, batch 64, buffer 1e5, lr 1e-4
    (actor) / 1e-3 (critics), tau 1e-3, Gaussian exploration 0.1 and target smoothing 0.2
    clipped at 0.5 (SB3's actions are scaled to [-1, 1], so these are fractions of the
    half-range, as ours), actor and targets every 2nd update, one update per env step.
    ``gain`` is the prior's ``K0,K1,K2,K3,u_max`` (from the parent: this process may run
    an interpreter without corerl_jax's packages).
    """
    sbx = benchlib.need("sbx", "sbx-rl", SBX_HINT)
    from stable_baselines3.common.noise import NormalActionNoise

    *k, u_max = (float(v) for v in gain.split(","))
    model = sbx.TD3("MlpPolicy", gym_cartpole(np.array([k]), u_max), learning_rate=1e-4,
                    qf_learning_rate=1e-3, buffer_size=100_000, learning_starts=64,
                    batch_size=64, tau=1e-3, gamma=0.99, train_freq=1, gradient_steps=1,
                    policy_delay=2, target_policy_noise=0.2, target_noise_clip=0.5,
                    action_noise=NormalActionNoise(np.zeros(1), 0.1 * np.ones(1)),
                    policy_kwargs={"net_arch": [64, 64]}, device="cpu", seed=0, verbose=0)
    model.learn(200)  # warm-up: set-up, jit compiles, buffer fill, first updates
    return _learn_side(model, steps)


def gymnax_cartpole():
    """Our cartpole (prior mixed in at :data:`LAM`) as a gymnax env with rejax's 5-tuple
    ``step`` (:func:`benchmarks.common.gymnax_cartpole`)."""
    benchlib.need("gymnax")
    return common.gymnax_cartpole(LAM)


def _rejax_side(algo, n_seeds: int, steps_per_seed: int):
    """``(side, info)``: ``algo.train`` vmapped over seeds, continued from its own state each
    call (as our chunks are), after an untimed call that fills its buffer or first rollout.

    The seeds are split over the host devices as our grid's runs are (one device per
    core). Left on the default device, rejax had one core's device and the second core
    only through XLA's intra-op threads: its PPO ran at 53-93 k env steps/s, jumping
    between the two within a run, against 93-124 k split over both devices.
    """
    import jax
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    n_dev = max(d for d in range(1, len(jax.devices()) + 1) if n_seeds % d == 0)
    split = NamedSharding(Mesh(np.asarray(jax.devices()[:n_dev]), ("seed",)),
                          PartitionSpec("seed"))
    keys = jax.random.split(jax.random.PRNGKey(0), n_seeds)
    state = jax.jit(jax.vmap(algo.init_state), out_shardings=split)(keys)
    train = jax.jit(jax.vmap(lambda ts: algo.train(train_state=ts)[0]), donate_argnums=0,
                    out_shardings=split)
    t0 = time.perf_counter()
    compiled = train.lower(state).compile()
    compile_s = time.perf_counter() - t0
    box = [jax.block_until_ready(compiled(state))]

    def step():
        box[0] = jax.block_until_ready(compiled(box[0]))

    return benchlib.rate(step, n_seeds * steps_per_seed), {
        "seeds": n_seeds, "devices": n_dev, "steps_per_seed": steps_per_seed,
        "compile_seconds": compile_s}


def _no_eval(algo, ts, rng):
    import jax.numpy as jnp

    return jnp.zeros(())


def _rejax_offpolicy(steps: int) -> dict:
    """What rejax's TD3 and SAC share here: our cartpole, one env, ``steps`` env steps per
    call, no evaluation, batch 64, buffer 1e4 (ours 1e5: its batch sampling without
    replacement costs O(buffer), so the smaller buffer favours it), gamma 0.99, tau 1e-3."""
    env = gymnax_cartpole()
    return {"env": env, "env_params": env.default_params, "total_timesteps": steps,
            "eval_freq": steps, "skip_initial_evaluation": True, "num_envs": 1,
            "buffer_size": 10_000, "fill_buffer": 64, "batch_size": 64, "learning_rate": 1e-3,
            "gamma": 0.99, "polyak": 0.999}


def rejax_td3_algo(steps: int, policy_delay: int):
    """rejax's TD3 of :func:`rejax_td3` (``steps`` env steps per ``train`` call, no eval)."""
    rejax = benchlib.need("rejax")
    noise = {} if policy_delay == 1 else {"exploration_noise": 1.0, "target_noise": 2.0,
                                          "target_noise_clip": 5.0}
    algo = rejax.TD3.create(**_rejax_offpolicy(steps), policy_delay=policy_delay, **noise,
                            actor_kwargs={"activation": "relu"},
                            critic_kwargs={"activation": "relu"})
    return algo.replace(eval_callback=_no_eval)


def rejax_sac_algo(steps: int):
    """rejax's SAC of :func:`rejax_sac` (``steps`` env steps per ``train`` call, no eval)."""
    rejax = benchlib.need("rejax")
    algo = rejax.SAC.create(**_rejax_offpolicy(steps), agent_kwargs={"activation": "relu"},
                            hidden_layer_sizes=(64, 64))
    return algo.replace(eval_callback=_no_eval)


def rejax_td3(n_seeds: int, steps: int, policy_delay: int = 1):
    """``(side, info)``: rejax TD3, batch 64, 64-64 ReLU, ``steps`` env steps per seed per
    call. ``policy_delay=1`` is as close to DDPG's update as it goes (the actor and the
    targets every step; two critics, which its loss needs); ``policy_delay=2`` is
    ``configs/cartpole_td3_cpu.yaml``'s TD3 (its noises in action units: 0.1, 0.2 and 0.5
    of the 10 N half-range)."""
    side, info = _rejax_side(rejax_td3_algo(steps, policy_delay), n_seeds, steps)
    if policy_delay == 1:
        note = ("TD3 with policy delay 1 (the actor every step, as DDPG); its 2 critics and"
                " target-policy noise kept (its loss unpacks two); buffer 1e4 (ours 1e5): its"
                " batch sampling without replacement costs O(buffer)")
    else:
        note = ("the same TD3 (2 critics taking the action at their input, target"
                f" smoothing, actor and targets every {policy_delay} env steps); buffer"
                " 1e4 (ours 1e5, which costs ours more)")
    return side, {**info, "policy_delay": policy_delay, "note": note}


def rejax_sac(n_seeds: int, steps: int):
    """``(side, info)``: rejax SAC as ``configs/cartpole_sac_cpu.yaml``'s: 64-64 ReLU, twin
    critics, the temperature learned towards an entropy of -1, actor, critics and
    temperature one step each per env step, ``steps`` env steps per seed per call."""
    side, info = _rejax_side(rejax_sac_algo(steps), n_seeds, steps)
    return side, {**info, "note": "the same SAC (2 critics taking the action at their input,"
                  " learned temperature, one update per env step); buffer 1e4 (ours 1e5,"
                  " which costs ours more); its log std clipped to [-10, 2] (ours squashed"
                  " into [-5, 2])"}


def rejax_ppo(n_seeds: int, updates: int):
    """``(side, info)``: rejax PPO, ``updates`` updates of 10 envs x 96 steps per call."""
    rejax = benchlib.need("rejax")
    env = gymnax_cartpole()
    per_update = 10 * 96
    steps = updates * per_update
    algo = rejax.PPO.create(env=env, env_params=env.default_params, total_timesteps=steps,
                            eval_freq=steps, skip_initial_evaluation=True, num_envs=10,
                            num_steps=96, num_minibatches=30, num_epochs=10, learning_rate=1e-3,
                            gamma=0.98, gae_lambda=0.95, clip_eps=0.2,
                            agent_kwargs={"activation": "tanh", "hidden_layer_sizes": (64, 64)})
    algo = algo.replace(eval_callback=_no_eval)
    side, info = _rejax_side(algo, n_seeds, steps)
    return side, {**info, "note": "10 envs x 96 steps (ours 100) per update, 30 (ours 31)"
                  " minibatches of 32, 10 epochs, 64-64 tanh: the same work per env step"
                  " within 1 %"}


def python_loop_ddpg(hidden, steps: int):
    """DDPG stepped from Python, as the original: host dispatch every env step (jitted
    actor and update, NumPy env and replay buffer), set up and warmed up: a callable
    timing ``steps`` more steps of the same run (steps/s)."""
    import jax
    import jax.numpy as jnp
    import optax

    from corerl_jax.learners.networks import Actor, Critic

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
    x = env.reset()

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

    def call(k=steps):
        nonlocal x
        for _ in range(k):
            x = step_once(x)
        jax.block_until_ready(state)

    call(2 * B)  # compile and fill a batch
    return benchlib.rate(call, steps)


def _group(args: list[str], work: float, modules: tuple = (), python: str | None = None,
           hint: str | None = None) -> benchlib.WorkerGroup:
    """A :class:`benchlib.WorkerGroup` of ``peers.py ARGS`` workers, one per core, run by
    ``python`` (default: this interpreter); raises :class:`benchlib.Skipped` first when one
    of ``modules`` (module, package) is missing there, saying ``hint``."""
    python = python or sys.executable
    for module, package in modules:
        if not benchlib.has_module(python, module):
            where = "" if python == sys.executable else f" for {python}"
            raise benchlib.Skipped(f"{package or module} is not installed{where}; "
                                   + (hint or benchlib.BENCH_EXTRA))
    return benchlib.WorkerGroup([__file__, *map(str, args)], work, python=python)


def sb3_group(steps: int):
    """``(side, info)``: SB3 DDPG, one process per core (torch beside XLA's threads would
    skew both), each timing ``steps`` more env steps of its own run per call."""
    side = _group(["sb3", steps], steps, (("stable_baselines3", "stable-baselines3"),
                                          ("torch", None), ("gymnasium", None)))
    return side, {"steps": steps, "copies": len(side.workers), "torch_threads": 1,
                  "note": f"one run per core ({len(side.workers)} at once), torch CPU, 1"
                          " thread, a process each"}


def sbx_group(steps: int):
    """``(side, info)``: SBX TD3 (:func:`sbx_td3`), one process per core, each timing
    ``steps`` more env steps of its own run per call, run by :func:`benchlib.peer_python`
    (SBX needs torch and stable-baselines3, which may live in a venv of their own)."""
    python = benchlib.peer_python()
    K, u_max = benchlib.prior_gain()
    gain = ",".join(repr(float(v)) for v in [*K.reshape(-1), u_max])
    t0 = time.perf_counter()
    side = _group(["sbx", steps, gain], steps, (("sbx", "sbx-rl"), ("torch", None),
                                               ("gymnasium", None)), python, SBX_HINT)
    version = subprocess.run([python, "-c", "import platform; print(platform.python_version())"],
                             capture_output=True, text=True, check=True).stdout.strip()
    return side, {"steps": steps, "copies": len(side.workers), "python": version,
                  "own_interpreter": python != sys.executable,
                  "setup_seconds": time.perf_counter() - t0,
                  "versions": benchlib.versions_in(python, ("sbx-rl", "jax", "torch")),
                  "note": f"one run per core ({len(side.workers)} at once), a process each;"
                          " jitted update dispatched from Python every env step; its critic"
                          " takes the action at its input layer"}


def python_loop_group(hidden, steps: int):
    """``(side, info)``: :func:`python_loop_ddpg`, one process per core, each timing
    ``steps`` more steps of its own run per call."""
    side = _group(["python_loop", ",".join(map(str, hidden)), steps], steps)
    return side, {"steps": steps, "copies": len(side.workers),
                  "note": f"one run per core ({len(side.workers)} at once), a process each;"
                          " jitted actor and update, NumPy env and buffer"}


def numpy_loop(steps: int):
    """``(side, info)``: one NumPy cartpole stepped in a Python loop (a worker's side of
    :func:`numpy_group`)."""
    env = benchlib.NumpyCartPole()

    def go():
        x = env.reset()
        for _ in range(steps):
            x, _, trunc = env.step(10.0 * np.tanh(5.0 * x[2]))
            if trunc:
                x = env.reset()

    return benchlib.rate(go, steps), {"steps": steps}


def numpy_group(steps: int):
    """``(side, info)``: one NumPy cartpole stepped in a Python loop, one process per
    core, each timing ``steps`` steps per call."""
    side = _group(["numpy", steps], steps)
    return side, {"steps": steps, "copies": len(side.workers)}


WORKERS = {  # peers.py NAME ARGS...: the worker side of the groups above
    "sb3": lambda steps: sb3_ddpg(int(steps)),
    "sbx": lambda steps, gain: sbx_td3(int(steps), gain),
    "python_loop": lambda hidden, steps: python_loop_ddpg(
        tuple(int(h) for h in hidden.split(",")), int(steps)),
    "numpy": lambda steps: numpy_loop(int(steps))[0],
}


if __name__ == "__main__":
    if len(sys.argv) < 2 or sys.argv[1] not in WORKERS:
        raise SystemExit(f"usage: peers.py {{{'|'.join(WORKERS)}}} ARGS... (started by a"
                         " WorkerGroup)")
    benchlib.serve(WORKERS[sys.argv[1]](*sys.argv[2:]))
