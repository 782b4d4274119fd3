"""What the studies and the speed measurements share: the folders they write to, printing
a report into a file as well, and a config cut to smoke size.

Imports nothing from ``benchmarks.studies`` or ``benchmarks.speed`` (both import it), and
nothing heavy at import time (a script imports it before it sets up jax's devices).
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]  # the repository root
REPORTS = ROOT / "benchmarks" / "reports"  # the studies' reports and figures
RESULTS = ROOT / "benchmarks" / "results"  # the speed measurements' JSON and tables


class tee:  # noqa: N801  (used as `with tee(...)`, like a function)
    """Print as usual and, given a folder, also keep what was printed in ``out / name``:
    the scripts that print their report can write it where the caller asks."""

    def __init__(self, out: Path | None, name: str):
        self.path = None if out is None else Path(out) / name
        self.parts: list[str] = []

    def write(self, text: str) -> int:
        self.parts.append(text)
        return self.stdout.write(text)

    def flush(self) -> None:
        self.stdout.flush()

    def __enter__(self):
        self.stdout, sys.stdout = sys.stdout, self
        return self

    def __exit__(self, *exc) -> None:
        sys.stdout = self.stdout
        if self.path is not None and exc[0] is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.path.write_text("".join(self.parts))


def smoke_sized(cfg):
    """``cfg`` cut to the sizes of the tests' tiny config of its learner
    (``tests/configs/tiny*.yaml``: networks, buffer, batch, episodes, chunks, warm-up),
    its env, prior, grid and options kept: what a script's ``--smoke`` runs, seconds, to
    check the script's code, not its numbers."""
    import yaml

    from corerl_jax import config as config_lib

    name = "tiny.yaml" if cfg.algo == "ddpg" else f"tiny_{cfg.algo}.yaml"
    tiny = yaml.safe_load((ROOT / "tests" / "configs" / name).read_text())
    d = config_lib.to_dict(cfg)
    d[cfg.algo].update(tiny[cfg.algo])
    d["mixing"]["warmup_episodes"] = tiny["mixing"]["warmup_episodes"]
    d["sweep"].update({k: tiny["sweep"][k] for k in ("episodes", "chunk_episodes",
                                                     "eval_every")})
    return config_lib.validate(config_lib.from_dict(d))


def gymnax_cartpole(lam: float):
    """Our cartpole as a gymnax env, the H-infinity prior mixed in at ``lam`` inside
    ``step_env`` (``clip((a + lam u_prior) / (1 + lam))``, ±10 N), 100-step episodes,
    ``step`` returning rejax 0.1.3's 5-tuple (``done = terminated | truncated``): how the
    peers (rejax) run on OUR env. Raises ImportError without gymnax."""
    import jax
    import jax.numpy as jnp
    import numpy as np
    from flax import struct
    from gymnax.environments import environment, spaces

    from corerl_jax.priors.cartpole import cartpole_prior
    from envs_jax import cartpole

    p = cartpole_prior("hinf")
    K = jnp.asarray(p.K, jnp.float32).reshape(1, -1)
    u_max = float(np.asarray(p.u_max).reshape(-1)[0])
    lam_default = lam  # a class body does not see an enclosing name it assigns itself

    @struct.dataclass
    class EnvState(environment.EnvState):
        x: jax.Array

    @struct.dataclass
    class EnvParams(environment.EnvParams):
        max_steps_in_episode: int = cartpole.EPISODE_STEPS
        lam: float = lam_default

    class CartPole(environment.Environment):
        @property
        def default_params(self):
            return EnvParams()

        def step_env(self, key, state, action, params):
            u_prior = jnp.clip(K @ state.x, -u_max, u_max)
            u = jnp.clip((jnp.reshape(action, (1,)) + params.lam * u_prior) / (1 + params.lam),
                         -10.0, 10.0)
            x = cartpole.dynamics(cartpole.Params(), state.x, u)
            state = EnvState(time=state.time + 1, x=x)
            done = jnp.array(False)
            return x, state, cartpole.reward(x), done, {}

        def reset_env(self, key, params):
            x = cartpole.sample_initial_state(key)
            return x, EnvState(time=0, x=x)

        def step(self, key, state, action, params=None):
            obs, state, r, term, trunc, info = super().step(key, state, action, params)
            return obs, state, r, jnp.logical_or(term, trunc), info

        def action_space(self, params=None):
            return spaces.Box(-10.0, 10.0, (1,), jnp.float32)

        def observation_space(self, params=None):
            return spaces.Box(-jnp.inf, jnp.inf, (4,), jnp.float32)

    return CartPole()


def gymnax_five_tuple(name: str):
    """gymnax's own env ``name`` (``"Pendulum-v1"``) with ``step`` returning rejax 0.1.3's
    5-tuple (``done = terminated | truncated``), as :func:`gymnax_cartpole` does for ours:
    ``(env, params)``. Raises ImportError without gymnax."""
    import gymnax
    import jax.numpy as jnp

    env, params = gymnax.make(name)

    class FiveTuple(type(env)):
        def step(self, key, state, action, params=None):
            obs, state, r, term, trunc, info = super().step(key, state, action, params)
            return obs, state, r, jnp.logical_or(term, trunc), info

    return FiveTuple(), params
