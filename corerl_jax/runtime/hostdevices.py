"""Split a CPU into one XLA device per core, before jax is imported (so this imports no jax).

One XLA:CPU program uses about one core however many runs are vmapped, so the sweep
shards its grid over host devices, each running its share on its own thread.
"""

from __future__ import annotations

import os
import sys

FLAG = "--xla_force_host_platform_device_count"


def requested_host_devices(argv: list[str]) -> int | None:
    """``--host-devices N`` from argv (None: not given or not an integer)."""
    for i, arg in enumerate(argv):
        if arg == "--host-devices" and i + 1 < len(argv):
            value = argv[i + 1]
        elif arg.startswith("--host-devices="):
            value = arg.split("=", 1)[1]
        else:
            continue
        try:
            return int(value)
        except ValueError:
            return None  # argparse reports it
    return None


def cores() -> int:
    """CPU cores this process may run on (its affinity mask), else ``os.cpu_count()``."""
    if hasattr(os, "sched_getaffinity"):
        return len(os.sched_getaffinity(0))
    return os.cpu_count() or 1


def configure_host_devices(argv: list[str], declared: int | None = None) -> bool:
    """Set XLA_FLAGS for ``--host-devices N``, else the config's ``declared`` count, else
    one per core, on the CPU platform; True if set. Not once jax is imported (too late),
    nor over a count XLA_FLAGS names."""
    if "jax" in sys.modules:
        return False
    flags = os.environ.get("XLA_FLAGS", "")
    if FLAG.lstrip("-") in flags:
        return False
    n = requested_host_devices(argv)
    if n is None or n <= 0:
        n = declared if declared else cores()
    os.environ["XLA_FLAGS"] = f"{flags} {FLAG}={n}".strip()
    return True
