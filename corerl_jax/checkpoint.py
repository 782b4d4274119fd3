"""Sweep checkpoints with orbax: the whole vmapped state plus the results so far.

A checkpoint is taken after a chunk of episodes and holds everything a run needs to go
on bit for bit: parameters, optimiser states, target networks, replay buffers, RNG keys
(the exploration noise is reset at every episode start, so it needs no saving) and
counters — the learner's state pytree as it is — plus the per-episode metrics gathered
so far and a small JSON record (chunks done, the resolved config, the device split).
orbax writes each step to a temporary directory and renames it when complete, so a kill
during a save leaves the previous checkpoint intact; the last ``keep`` are kept.
"""

from __future__ import annotations

import contextlib
import io
import json
from pathlib import Path
from typing import Any

import jax
import numpy as np

with contextlib.redirect_stdout(io.StringIO()):
    import orbax.checkpoint as ocp

DIRNAME = "checkpoints"


class ResumeError(ValueError):
    """A checkpoint cannot be resumed with this config (the message says why)."""


def _manager(out_dir: Path, keep: int) -> ocp.CheckpointManager:
    options = ocp.CheckpointManagerOptions(
        max_to_keep=keep, enable_async_checkpointing=False, create=True
    )
    return ocp.CheckpointManager((out_dir / DIRNAME).resolve(), options=options)


def latest_step(out_dir: Path) -> int | None:
    """Number of chunks done at the newest complete checkpoint in ``out_dir`` (or None)."""
    if not (out_dir / DIRNAME).is_dir():
        return None
    with _manager(out_dir, keep=1) as mngr:
        return mngr.latest_step()


def save(out_dir: Path, chunks_done: int, state: Any, metrics: dict[str, np.ndarray],
         record: dict, keep: int) -> None:
    """Save the state after ``chunks_done`` chunks (a complete, atomic orbax step)."""
    with _manager(out_dir, keep) as mngr:
        mngr.save(
            chunks_done,
            args=ocp.args.Composite(
                state=ocp.args.StandardSave(state),
                episode_metrics=ocp.args.StandardSave(metrics),
                record=ocp.args.JsonSave({**record, "chunks_done": chunks_done}),
            ),
        )
        mngr.wait_until_finished()


def restore(out_dir: Path, step: int, like_state: Any,
            like_metrics: dict[str, np.ndarray]) -> tuple[Any, dict[str, np.ndarray]]:
    """Restore checkpoint ``step`` into arrays shaped and sharded like ``like_*``.

    ``step`` comes from :func:`check_resumable`, which refuses a mismatched checkpoint.
    """
    with _manager(out_dir, keep=1) as mngr:
        abstract_state = jax.tree.map(ocp.utils.to_shape_dtype_struct, like_state)
        abstract_metrics = jax.tree.map(ocp.utils.to_shape_dtype_struct, like_metrics)
        restored = mngr.restore(
            step,
            args=ocp.args.Composite(
                state=ocp.args.StandardRestore(abstract_state),
                episode_metrics=ocp.args.StandardRestore(abstract_metrics),
            ),
        )
    metrics = {k: np.asarray(v) for k, v in restored["episode_metrics"].items()}
    return restored["state"], metrics


def check_resumable(out_dir: Path | None, record: dict) -> int:
    """The newest checkpoint's step if it matches ``record``, else :class:`ResumeError`."""
    step = None if out_dir is None else latest_step(out_dir)
    if step is None:
        raise ResumeError(f"--resume: no complete checkpoint in {out_dir}/{DIRNAME}")
    with _manager(out_dir, keep=1) as mngr:
        saved = mngr.restore(step, args=ocp.args.Composite(record=ocp.args.JsonRestore()))
    _check_same(saved["record"], record)
    return step


def _flatten(d: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(d, dict):
        out = {}
        for k, v in d.items():
            out.update(_flatten(v, f"{prefix}.{k}" if prefix else str(k)))
        return out
    return {prefix: d}


def _check_same(saved: dict, current: dict) -> None:
    a = _flatten({k: v for k, v in saved.items() if k != "chunks_done"})
    b = _flatten(current)
    for key in sorted(set(a) | set(b)):
        if json.dumps(a.get(key)) != json.dumps(b.get(key)):
            raise ResumeError(
                f"--resume: the checkpoint was made with {key} = {a.get(key)!r}, but this"
                f" run has {key} = {b.get(key)!r}; rerun with {key} = {a.get(key)!r} (the"
                " checkpoint's whole config: checkpoints/<step>/record/ in the output"
                " directory) or start afresh with --overwrite"
            )
