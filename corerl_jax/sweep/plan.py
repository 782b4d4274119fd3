"""What a sweep will run (grid, devices, padding) and the memory it needs, before compiling."""

from __future__ import annotations

import dataclasses
import math

import jax
import numpy as np

from corerl_jax import grid as grid_lib
from corerl_jax.config import Config


@dataclasses.dataclass(frozen=True)
class Plan:
    """What will run, computed before anything is compiled."""

    variants: list
    n_runs: int  # axis points x variants x seeds
    n_devices: int
    n_padded: int  # runs after padding to a multiple of n_devices
    state_bytes_per_run: int
    buffer_bytes_per_run: int
    available_bytes: int | None

    n_local_devices: int = 0  # devices of this process in the mesh (0: all of them)
    # per-run arrays that live only inside the chunk (an on-policy rollout batch); the
    # replay buffer of DDPG is part of the state and counted in state_bytes_per_run
    transient_bytes_per_run: int = 0
    points: list = dataclasses.field(default_factory=lambda: [{}])  # grid.axis_points

    @property
    def n_local_runs(self) -> int:
        """Runs held by this process (all of them unless ``--distributed``)."""
        local = self.n_local_devices or self.n_devices
        return self.n_padded * local // self.n_devices

    @property
    def estimate_bytes(self) -> int:
        """Bytes this process needs: 1.25 x its runs' training states plus transient arrays."""
        # Memory of this process. The chunk donates its input state; allow 25% for
        # temporaries and outputs.
        per_run = self.state_bytes_per_run + self.transient_bytes_per_run
        return int(1.25 * self.n_local_runs * per_run)


def available_memory_bytes(device) -> int | None:
    """Free memory of the device (host RAM for CPU devices), None if unknown."""
    if device.platform == "cpu":
        try:
            with open("/proc/meminfo") as f:
                for line in f:
                    if line.startswith("MemAvailable:"):
                        return int(line.split()[1]) * 1024
        except OSError:
            return None
        return None
    try:
        stats = device.memory_stats() or {}
        return int(stats["bytes_limit"]) - int(stats.get("bytes_in_use", 0))
    except (KeyError, TypeError, AttributeError):
        return None


def make_plan(cfg: Config, agent) -> Plan:
    """The :class:`Plan` of ``cfg``: runs padded to the devices, state and buffer bytes, memory."""
    vs = grid_lib.variants(cfg)
    n_runs = grid_lib.n_cells(cfg, vs) * cfg.sweep.seeds
    # several processes: every device takes part (padded runs fill the spare ones)
    n_devices = len(jax.devices()) if jax.process_count() > 1 else min(len(jax.devices()),
                                                                        n_runs)
    n_padded = math.ceil(n_runs / n_devices) * n_devices
    hp1 = jax.tree.map(lambda x: x[0], grid_lib.hparams(cfg, vs[:1]))
    key = jax.ShapeDtypeStruct((2,), np.uint32)  # abstract: nothing runs or compiles
    shapes = jax.eval_shape(agent.init, key, hp1)
    state_bytes = sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(shapes))
    buffer_bytes = agent.buffer_bytes()
    transient = 0 if agent.buffer_in_state else buffer_bytes
    return Plan(vs, n_runs, n_devices, n_padded, state_bytes, buffer_bytes,
                available_memory_bytes(jax.local_devices()[0]), jax.local_device_count(),
                transient_bytes_per_run=transient, points=grid_lib.axis_points(cfg))


def _gb(n: float) -> str:
    return f"{n / 1e9:.2f} GB"


def describe(plan: Plan, cfg: Config) -> str:
    """Two log lines before compiling: the grid (variants x seeds, devices) and the memory."""
    dev = jax.devices()[0]
    avail = "unknown" if plan.available_bytes is None else _gb(plan.available_bytes)
    axes = "".join(f"{len(v)} {k} ({', '.join(f'{x:g}' for x in v)}) x "
                   for k, v in cfg.sweep.axes.items())
    return (
        f"grid: {axes}{len(plan.variants)} variants x {cfg.sweep.seeds} seeds ="
        f" {plan.n_runs} runs"
        f" ({', '.join(v.name for v in plan.variants)}), {cfg.sweep.episodes} episodes each,"
        f" on {plan.n_devices} {dev.platform} device(s)"
        + (f" of {jax.process_count()} processes" if jax.process_count() > 1 else "")
        + (f" (padded to {plan.n_padded})" if plan.n_padded != plan.n_runs else "")
        + f"\nmemory estimate: {_gb(plan.estimate_bytes)} (replay/rollout buffers"
        f" {_gb(plan.n_local_runs * plan.buffer_bytes_per_run)}); available {avail}"
    )


def check_memory(plan: Plan) -> None:
    """``MemoryError`` (saying what to lower) above 90 % of the available memory, if known."""
    if plan.available_bytes is not None and plan.estimate_bytes > 0.9 * plan.available_bytes:
        raise MemoryError(
            f"the sweep needs about {_gb(plan.estimate_bytes)} but only"
            f" {_gb(plan.available_bytes)} is available: lower ddpg.buffer_size (or"
            f" n_envs of an on-policy learner; now {_gb(plan.buffer_bytes_per_run)} of buffers"
            " per run) or run fewer seeds/variants"
        )


def checkpoints_enabled(cfg: Config) -> bool:
    """Whether ``cfg`` takes checkpoints (by time, by chunk count, or both)."""
    return bool(cfg.sweep.checkpoint_every or cfg.sweep.checkpoint_minutes)


def disk_estimate(plan: Plan, cfg: Config, metric_floats: int, process: int = 0,
                  checkpoints: bool = True) -> tuple[int, str]:
    """Bytes of disk this process needs in ``--out`` (an upper bound) and what they are.

    Up to ``keep_checkpoints + 1`` checkpoints of this process's runs exist at once;
    process 0 also writes the outputs. ``metric_floats``: float32 values per run and episode.
    """
    episodes = math.ceil(cfg.sweep.episodes / cfg.sweep.chunk_episodes) * cfg.sweep.chunk_episodes
    metrics = plan.n_local_runs * episodes * metric_floats * 4
    one = plan.n_local_runs * plan.state_bytes_per_run + metrics
    n_ckpt = cfg.sweep.keep_checkpoints + 1 if checkpoints and checkpoints_enabled(cfg) else 0
    shard = metrics if jax.process_count() > 1 else 0
    outputs = (plan.n_runs * cfg.sweep.episodes * metric_floats * 16 + (16 << 20)
               if process == 0 else 0)
    what = (f"{n_ckpt} checkpoints of {_gb(one)}, outputs {_gb(outputs + shard)}" if n_ckpt
            else f"outputs {_gb(outputs + shard)}")
    return n_ckpt * one + outputs + shard, what
