"""A finished sweep's final policies as one portable file pair in its output folder.

``policies.msgpack`` (flax.serialization): per run, the learner's final state without its
replay buffer and optimiser states, its traced hyper-parameters (λ, the adaptive rule's
constants) and its prior's arrays, each leaf stacked ``[runs, ...]`` in the sweep's run
order. ``policies.json``: what each row is (variant, seed, axis point, λ), the prior's
kind and options, the observation's layout, the config, and the episode index the λ
schedule is at. :mod:`corerl_jax.policies` rebuilds the structures from the config
and fills them with these numbers.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

from corerl_jax.sweep.outdir import POLICIES_FILE, POLICIES_META

FORMAT = 1
DROPPED = ("buffer",)  # the replay buffer: what a policy never reads, and most of the bytes


def strip(ts):
    """``ts`` without what acting never reads: the replay buffer and optimiser states."""
    names = [f.name for f in dataclasses.fields(ts)]
    gone = {n: None for n in names if n in DROPPED or n == "opt" or n.endswith("_opt")}
    return ts.replace(**gone)


@dataclasses.dataclass
class Exported:
    """The host copies a sweep hands to :func:`write`: leaves ``[n_runs, ...]``."""

    state: object
    hp: object
    prior: object
    episode: int  # the λ schedule's episode of an evaluation after the last one


def from_sweep(sw, state) -> Exported | None:
    """The first ``n_runs`` rows of ``state``, ``sw.hp`` and the prior(s), on the host;
    None when this process does not hold every row (``--distributed``)."""
    import jax
    import numpy as np

    if jax.process_count() > 1:
        return None
    n = sw.plan.n_runs
    rows = jax.tree.map(lambda x: np.asarray(x)[:n], jax.device_get(strip(state)))
    hp = jax.tree.map(lambda x: np.asarray(x)[:n], jax.device_get(sw.hp))
    prior = jax.device_get(sw.prior)
    if not _per_run(sw):
        prior = jax.tree.map(lambda x: np.repeat(np.asarray(x)[None], n, axis=0), prior)
    else:
        prior = jax.tree.map(lambda x: np.asarray(x)[:n], prior)
    return Exported(rows, hp, prior, final_episode(sw.agent, sw.cfg.sweep.episodes))


def _per_run(sw) -> bool:
    from corerl_jax import grid as grid_lib

    return bool(grid_lib.prior_keys(sw.cfg))


def final_episode(agent, episodes: int) -> int:
    """The episode index the last evaluation passes to the λ schedule: the last episode
    (on-policy: the first env's episode of the last iteration)."""
    n_envs = getattr(agent.config, "n_envs", None)
    if hasattr(agent, "policy_mean") and n_envs:
        return (max(episodes, 1) - 1) // n_envs * n_envs
    return episodes - 1


def run_records(cfg, variants, points, metrics) -> list[dict]:
    """One record per run, in run order: variant, seed, axis point, λ, diverged."""
    import numpy as np

    seeds = cfg.sweep.seeds
    diverged = np.asarray(metrics["diverged"])[..., -1] > 0  # [cells, seeds]
    out = []
    for k, point in enumerate(points):
        for v_i, v in enumerate(variants):
            cell = k * len(variants) + v_i
            for s in range(seeds):
                out.append({"index": len(out), "variant": v.name, "seed": s,
                            "point": dict(point), "lam_mode": v.lam_mode,
                            "lam": None if v.is_adaptive else float(v.lam),
                            "rule": v.rule, "diverged": bool(diverged[cell, s])})
    return out


def observation_layout(env_name: str) -> list | None:
    """The observation's entries and scalings where the project knows them (racecar)."""
    if env_name.rpartition(":")[2] != "racecar":
        return None
    from envs_jax.racecar import OBSERVATION_LAYOUT

    return [list(x) for x in OBSERVATION_LAYOUT]


def write(out_dir: Path, exported: Exported, cfg, variants, points, metrics, env) -> list[Path]:
    """Write ``policies.msgpack`` and ``policies.json`` into ``out_dir``; their paths."""
    import jax
    import numpy as np
    from flax import serialization

    from corerl_jax import config as config_lib
    from corerl_jax.runtime import atomic

    blob = serialization.msgpack_serialize({
        "format": FORMAT,
        "state": serialization.to_state_dict(exported.state),
        "hp": serialization.to_state_dict(exported.hp),
        "prior": serialization.to_state_dict(exported.prior),
    })
    meta = {
        "format": FORMAT, "file": POLICIES_FILE, "algo": cfg.algo,
        "env": {"name": cfg.env.name, "observation_size": int(env.observation_size),
                "action_size": int(env.action_size),
                "action_low": np.asarray(env.action_low).tolist(),
                "action_high": np.asarray(env.action_high).tolist(),
                "observation": observation_layout(cfg.env.name)},
        "prior": {"kind": cfg.prior.kind, "options": dict(cfg.prior.options),
                  "arrays": jax.tree.map(lambda x: np.asarray(x)[0].tolist(),
                                         serialization.to_state_dict(exported.prior))},
        "episode": int(exported.episode),
        "lam_schedule": cfg.learner.mixing.lam_schedule,
        "runs": run_records(cfg, variants, points, metrics),
        "config": config_lib.to_dict(cfg),
    }
    paths = [out_dir / POLICIES_FILE, out_dir / POLICIES_META]
    atomic.atomic_write(paths[0], lambda f: f.write(blob), binary=True)
    text = json.dumps(meta, indent=1, default=str)
    atomic.atomic_write(paths[1], lambda f: f.write(text))
    return paths


def read_meta(out_dir: str | Path) -> dict:
    """``policies.json`` of ``out_dir``; FileNotFoundError saying what writes it."""
    out = Path(out_dir)
    path = out / POLICIES_META
    if not path.exists():
        why = ("the sweep has not finished" if not (out / "meta.json").exists() else
               "it was written by a version that did not export policies")
        raise FileNotFoundError(
            f"{out}: no exported policies ({POLICIES_META}; {why}). A finished sweep writes"
            f" them beside results.csv: run it again with --out {out} --overwrite")
    return json.loads(path.read_text())


def points_of(meta: dict) -> list[dict]:
    """The export's axis points in run order (``[{}]`` without axes)."""
    seen = {json.dumps(r["point"], sort_keys=True): r["point"] for r in meta["runs"]}
    return list(seen.values())


def find_run(meta: dict, variant: str, seed: int, point: int | None = None,
             where: str = "") -> dict:
    """The run record of ``(variant, seed)`` (``point``: the axis point's index when the
    sweep has axes); ValueError naming the variants and seeds there are."""
    runs = meta["runs"]
    variants = list(dict.fromkeys(r["variant"] for r in runs))
    seeds = sorted({r["seed"] for r in runs})
    points = [json.dumps(p, sort_keys=True) for p in points_of(meta)]
    if variant not in variants:
        raise ValueError(f"{where}variant {variant!r} is not in the export; its variants:"
                         f" {', '.join(variants)} (seeds {seeds[0]}..{seeds[-1]})")
    if not hasattr(seed, "__index__") or int(seed) not in seeds:
        raise ValueError(f"{where}seed {seed!r} is not in the export; its seeds:"
                         f" {seeds[0]}..{seeds[-1]} (variants {', '.join(variants)})")
    if point is None:
        if len(points) > 1:
            raise ValueError(f"{where}the sweep has {len(points)} axis points: pass point="
                             f"0..{len(points) - 1} ({'; '.join(points)})")
        point = 0
    if not 0 <= point < len(points):
        raise ValueError(f"{where}point {point} is not in 0..{len(points) - 1}")
    for r in runs:
        if (r["variant"], r["seed"], json.dumps(r["point"], sort_keys=True)) == (
                variant, int(seed), points[point]):
            return r
    raise ValueError(f"{where}no run {variant!r} seed {seed} at point {point}")
