"""(4) Memory: bytes per run and the largest grid that fits in 24 GiB.

    python benchmarks/speed/memory.py [--out benchmarks/results]

Shapes only (``jax.eval_shape`` of ``agent.init``: nothing is allocated or compiled),
plus an on-policy learner's rollout batch (a temporary of the chunk), split into
replay/rollout buffers, parameters (networks and target networks) and
optimizer state. The largest grid uses the sweep's own estimate (``sweep.Plan``: 1.25 x
the state, for the donated chunk's temporaries and outputs).
"""

from __future__ import annotations

import sys
from pathlib import Path

if __name__ == "__main__":  # run as a file: import `benchmarks` from the repo root
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from benchmarks import common
from benchmarks.speed import benchlib

BUDGET = 24 * 2**30
SETTINGS = {"cpu_default": {"ddpg": "configs/cartpole_ddpg_cpu.yaml",
                            "ppo": "configs/cartpole_ppo_cpu.yaml"},
            "paper": {"ddpg": "configs/cartpole_ddpg.yaml", "ppo": "configs/cartpole_ppo.yaml"}}


def _bytes(tree) -> int:
    import jax

    return sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(tree))


def per_run(config_path: str) -> dict:
    import jax
    import numpy as np

    from corerl_jax import config as config_lib
    from corerl_jax import grid as grid_lib
    from corerl_jax import sweep as sweep_lib

    cfg = config_lib.load(common.ROOT / config_path)
    env = sweep_lib.make_env(cfg)
    agent = sweep_lib.make_agent(cfg, env)
    hp1 = jax.tree.map(lambda x: x[0], grid_lib.hparams(cfg, grid_lib.variants(cfg)[:1]))
    shapes = jax.eval_shape(agent.init, jax.ShapeDtypeStruct((2,), np.uint32), hp1)
    fields = {f: getattr(shapes, f) for f in shapes.__dataclass_fields__}
    state = _bytes(shapes)
    buffers = _bytes(fields.get("buffer", ()))  # DDPG's replay buffer is in the state;
    transient = 0 if buffers else agent.buffer_bytes()  # an on-policy rollout is not
    buffers = buffers or transient
    opt = sum(_bytes(v) for k, v in fields.items() if "opt" in k)
    total = state + transient
    params = sum(_bytes(v) for k, v in fields.items()
                 if k in ("actor", "critic", "target_actor", "target_critic", "policy", "log_std",
                          "value"))
    estimate = int(1.25 * total)
    return {"config": config_path, "algo": cfg.algo, "total_bytes": total,
            "buffer_bytes": buffers, "param_bytes": params,
            "optimizer_bytes": opt, "other_bytes": total - buffers - params - opt,
            "estimate_bytes_per_run": estimate, "largest_grid_24GiB": BUDGET // estimate}


def run(mode: str) -> dict:
    res: dict = {"budget_bytes": BUDGET, "settings": {}}
    rows = []
    for setting, algos in SETTINGS.items():
        for algo, path in algos.items():
            r = per_run(path)
            res["settings"][f"{setting}_{algo}"] = r
            mb = lambda x: f"{x / 2**20:,.2f}"  # noqa: E731
            rows.append([f"{setting} ({path})", algo.upper(), mb(r["buffer_bytes"]),
                         mb(r["param_bytes"]), mb(r["optimizer_bytes"]), mb(r["total_bytes"]),
                         f"{r['largest_grid_24GiB']:,}"])
    res["table"] = benchlib.md_table(
        ["setting", "learner", "buffers MiB", "params MiB (+targets)", "optimizer MiB",
         "per run MiB", "largest grid in 24 GiB"], rows) + (
        "\n\nLargest grid = 24 GiB / (1.25 x bytes per run), the sweep's own estimate.")
    return res


if __name__ == "__main__":
    sys.exit(benchlib.main_for("memory", "Memory per run", run))
