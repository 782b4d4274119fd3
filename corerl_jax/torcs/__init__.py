"""Drive a real TORCS (with the SCR server patch) from the host: protocol, client, env.

- :mod:`~corerl_jax.torcs.protocol`: the SCR text messages (init string, sensor
  parsing, action formatting) and the racecar env's observation/reward in NumPy;
- :mod:`~corerl_jax.torcs.client`: :class:`ScrClient`, the UDP client (identification,
  timeouts with retries, shutdown/restart events);
- :mod:`~corerl_jax.torcs.launcher`: :class:`ServerLauncher`, (re)starts a server from a
  user-given command and stops only the process it started;
- :mod:`~corerl_jax.torcs.env`: :class:`TorcsEnv` (gymnasium-like ``reset``/``step``
  with the JAX racecar's observation and reward) and host loops to evaluate a policy
  and to train DDPG against the server.

See docs/torcs.md for what a user needs to run it.
"""

from corerl_jax.torcs.client import ScrClient, ServerEvent
from corerl_jax.torcs.env import TorcsEnv, evaluate, mixed_policy, train_ddpg
from corerl_jax.torcs.launcher import ServerLauncher, ServerStartError

__all__ = ["ScrClient", "ServerEvent", "ServerLauncher", "ServerStartError", "TorcsEnv",
           "evaluate", "mixed_policy", "train_ddpg"]
