"""Drive a real TORCS (with the SCR server patch) from the host; see docs/torcs.md.

:mod:`.protocol` (the SCR messages, the racecar's observation and reward in NumPy),
:mod:`.client` (the UDP client), :mod:`.launcher` (starts and stops only its own server)
and :mod:`.env` (a gymnasium-like env and host loops to evaluate and train DDPG).
"""

from corerl_jax.torcs.client import ScrClient, ServerEvent
from corerl_jax.torcs.env import TorcsEnv, evaluate, mixed_policy, train_ddpg
from corerl_jax.torcs.launcher import ServerLauncher, ServerStartError

__all__ = ["ScrClient", "ServerEvent", "ServerLauncher", "ServerStartError", "TorcsEnv",
           "evaluate", "mixed_policy", "train_ddpg"]
