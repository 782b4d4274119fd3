"""Sweep checkpoints: the learner state and the results so far, written in the background.

A checkpoint, taken after a chunk, holds what a run needs to go on bit for bit: the
learner's state pytree as it is (replay buffers, RNG keys and exploration noise included),
the metrics so far and a JSON record (chunks done, resolved config, device split).

Format: ``checkpoints/<chunks done>/``, one ``.npy`` per array and ``record.json`` (each
file's shape, dtype and SHA-256, written last). Not orbax: each process of a
``--distributed`` sweep writes its own rows with no cross-process step, a replay buffer
is saved up to its filled slots, and every array is verified on resume.

:class:`Checkpointer` writes on a thread while the next chunk runs (a temporary folder,
fsynced, renamed: a kill leaves the older ones intact). Processes may finish a step at
different times, so :func:`prune` removes only steps older than one all of them hold.
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import shutil
import threading
from pathlib import Path
from typing import Any

import jax
import numpy as np

from corerl_jax.runtime.atomic import fsync_dir

DIRNAME = "checkpoints"
FORMAT = 2
RECORD = "record.json"
TMP_SUFFIX = ".tmp"


class ResumeError(ValueError):
    """A checkpoint cannot be resumed with this config (the message says why)."""


class DiskError(OSError):
    """Writing to the output folder failed (no space, quota, read-only): one line."""


def disk_error(e: OSError, path: Path, what: str) -> DiskError:
    """``e`` as a :class:`DiskError` naming ``path`` and what was being written."""
    reason = e.strerror or str(e)
    hint = {errno.ENOSPC: "; free space (or lower sweep.keep_checkpoints) and --resume",
            errno.EDQUOT: "; the quota is full: free space and --resume",
            errno.EROFS: "; the file system is read-only"}.get(e.errno, "")
    return DiskError(e.errno, f"disk: could not write {path} ({what}): {reason}{hint}")


def root(out_dir: Path, process: int = 0, n_processes: int = 1) -> Path:
    """The checkpoint folder of one process (``process-<i>/`` under several processes)."""
    base = Path(out_dir) / DIRNAME
    return base if n_processes == 1 else base / f"process-{process}"


def steps(folder: Path) -> list[int]:
    """Steps with a complete record in ``folder``, newest first."""
    if not folder.is_dir():
        return []
    return sorted((int(p.name) for p in folder.iterdir()
                   if p.name.isdigit() and (p / RECORD).is_file()), reverse=True)


def latest_step(out_dir: Path) -> int | None:
    """Chunks done at the newest complete checkpoint of ``out_dir`` (process 0's), or None."""
    folder = root(out_dir)
    if (folder / "process-0").is_dir() and not steps(folder):
        folder = folder / "process-0"
    found = steps(folder)
    return found[0] if found else None


def clean_temporary(folder: Path) -> list[Path]:
    """Remove unfinished writes in ``folder`` (``.<step>.tmp``, ``*.orbax-checkpoint-tmp*``);
    only the output folder lock's holder calls it, so no write is in progress."""
    removed = []
    for p in folder.iterdir() if folder.is_dir() else ():
        if p.name.endswith(TMP_SUFFIX) or ".orbax-checkpoint-tmp" in p.name:
            shutil.rmtree(p, ignore_errors=True)
            removed.append(p)
    return removed


# --- the state as named host arrays --------------------------------------------------------
def _name(path) -> str:
    parts = []
    for k in path:
        parts.append(str(getattr(k, "name", getattr(k, "key", getattr(k, "idx", k)))))
    return "/".join(parts)


def local_rows(x) -> np.ndarray:
    """This process's rows of a grid-sharded array, in row order, as an owned host copy."""
    if isinstance(x, np.ndarray) or getattr(x, "is_fully_addressable", True):
        return np.array(x)  # a copy: the next chunk may reuse (donate) the device buffer
    blocks = {}
    for s in x.addressable_shards:
        blocks.setdefault(s.index[0].start or 0, s.data)
    return np.concatenate([np.asarray(blocks[k]) for k in sorted(blocks)])


def _is_buffer(x) -> bool:
    """A node that saves only a part of itself: it has ``filled_part()`` (a replay buffer)."""
    return callable(getattr(type(x), "filled_part", None))


def _filled(tree):
    """``tree`` with each such node as its ``filled_part()``: a leading part of each leaf
    along its axis 1, the rest zeros by construction (:func:`load_step` pads them back)."""
    return jax.tree.map(lambda x: x.filled_part() if _is_buffer(x) else x, tree,
                        is_leaf=_is_buffer)


def named_arrays(host_state, metrics: dict) -> list[tuple[str, np.ndarray, tuple]]:
    """``[(name, array, full shape)]`` of a host state (buffers cut) and the metrics."""
    full = {_name(p): np.shape(x)
            for p, x in jax.tree_util.tree_flatten_with_path(host_state)[0]}
    cut = jax.tree_util.tree_flatten_with_path(_filled(host_state))[0]
    items = [(f"state/{_name(p)}", np.asarray(x), full[_name(p)]) for p, x in cut]
    items += [(f"metrics/{k}", np.asarray(v), np.shape(v)) for k, v in sorted(metrics.items())]
    return items


def digest(a: np.ndarray) -> str:
    """SHA-256 of an array's bytes (C order)."""
    return hashlib.sha256(np.ascontiguousarray(a).reshape(-1).view(np.uint8)).hexdigest()


# --- writing -------------------------------------------------------------------------------
def _write_array(path: Path, a: np.ndarray) -> None:
    with path.open("wb") as f:
        np.save(f, a, allow_pickle=False)
        f.flush()
        os.fsync(f.fileno())


def prune(folder: Path, keep: int, below: int | None = None) -> list[int]:
    """Remove the steps of ``folder`` beyond its newest ``keep``; with ``below``, only those
    older than step ``below`` (a step every process holds). Returns the steps removed."""
    old = [s for s in steps(folder)[keep:] if below is None or s < below]
    for step in old:
        shutil.rmtree(folder / str(step), ignore_errors=True)
    return old


def write_step(folder: Path, step: int, items: list, record: dict,
               keep: int | None) -> Path:
    """Write one checkpoint atomically and prune to ``keep`` (None: the caller prunes).
    Raises :class:`DiskError` on an OSError, after removing its own temporary folder."""
    tmp = folder / f".{step}{TMP_SUFFIX}"
    final = folder / str(step)
    current = tmp
    try:
        folder.mkdir(parents=True, exist_ok=True)
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir()
        files = []
        for i, (name, a, full_shape) in enumerate(items):
            a = np.ascontiguousarray(a)
            current = tmp / f"{i:04d}.npy"
            _write_array(current, a)
            files.append({"name": name, "file": current.name, "shape": list(a.shape),
                          "full_shape": list(full_shape), "dtype": a.dtype.str,
                          "sha256": digest(a)})
        current = tmp / RECORD
        text = json.dumps({"format": FORMAT, "chunks_done": step, "record": record,
                           "files": files}, indent=1)
        with current.open("w") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        current = final
        if final.exists():  # a corrupt step being redone: the new one replaces it
            old = folder / f".{step}.old{TMP_SUFFIX}"
            final.rename(old)
            tmp.rename(final)
            shutil.rmtree(old, ignore_errors=True)
        else:
            tmp.rename(final)
        fsync_dir(folder)
    except OSError as e:
        shutil.rmtree(tmp, ignore_errors=True)
        raise disk_error(e, current, f"checkpoint after chunk {step}") from None
    if keep is not None:
        prune(folder, keep)
    return final


class Checkpointer:
    """Writes one process's checkpoints on a thread, one at a time: ``host_copy`` (blocks)
    then ``submit`` (returns at once); the next ``submit``, ``check`` or ``wait`` raises a
    write's :class:`DiskError`. ``written``: the newest step done (``start`` before any)."""

    def __init__(self, out_dir: Path, keep: int, process: int = 0, n_processes: int = 1,
                 start: int = 0):
        self.root = root(out_dir, process, n_processes)
        self.keep = keep
        self.process, self.n_processes = process, n_processes
        self.written = start
        self._thread: threading.Thread | None = None
        self._error: BaseException | None = None

    @staticmethod
    def host_copy(state):
        """This process's rows of every leaf of ``state``, copied to host memory."""
        return jax.tree.map(local_rows, state)

    def submit(self, step: int, host_state, metrics: dict, record: dict) -> None:
        """Write ``host_state`` and a copy of ``metrics`` as step ``step`` in the background."""
        self.wait()
        items = named_arrays(host_state, {k: np.array(v) for k, v in metrics.items()})
        rec = {**record, "process": self.process, "n_processes": self.n_processes}

        def work():
            try:
                write_step(self.root, step, items, rec,
                           self.keep if self.n_processes == 1 else None)
                self.written = step
            except BaseException as e:  # re-raised on the run's thread
                self._error = e

        self._thread = threading.Thread(target=work, name=f"checkpoint-{step}", daemon=True)
        self._thread.start()

    def prune(self, common: int) -> list[int]:
        """Remove this process's steps beyond ``keep`` older than ``common``, a step every
        process has written (a write in progress is of a newer step: it is left alone)."""
        return prune(self.root, self.keep, below=common)

    def check(self) -> None:
        """Raise the error of a finished write, if any (does not wait)."""
        if self._thread is not None and not self._thread.is_alive():
            self.wait()

    def wait(self) -> None:
        """Wait for the write in progress; raise its error, if any."""
        if self._thread is not None:
            self._thread.join()
            self._thread = None
        if self._error is not None:
            error, self._error = self._error, None
            raise error


def save(out_dir: Path, chunks_done: int, state: Any, metrics: dict[str, np.ndarray],
         record: dict, keep: int) -> None:
    """Save a host (or single-process) ``state`` after ``chunks_done`` chunks and wait."""
    ckpt = Checkpointer(Path(out_dir), keep)
    ckpt.submit(chunks_done, ckpt.host_copy(state), metrics, record)
    ckpt.wait()


# --- reading -------------------------------------------------------------------------------
def read_record(folder: Path, step: int) -> dict:
    """The ``record.json`` of one step (:class:`ResumeError` if unreadable)."""
    try:
        return json.loads((folder / str(step) / RECORD).read_text())
    except (OSError, ValueError) as e:
        raise ResumeError(f"checkpoint {folder / str(step)}: record.json unreadable ({e})")\
            from None


def load_step(folder: Path, step: int) -> tuple[dict[str, np.ndarray], dict]:
    """Every array of one step, verified against its digest, padded to full shape;
    :class:`ResumeError` names the first missing, truncated or altered file."""
    rec = read_record(folder, step)
    if rec.get("format") != FORMAT:
        raise ResumeError(f"checkpoint {folder / str(step)} has format {rec.get('format')!r},"
                          f" this version reads format {FORMAT}")
    arrays = {}
    for f in rec["files"]:
        path = folder / str(step) / f["file"]
        try:
            a = np.load(path, allow_pickle=False)
        except (OSError, ValueError, EOFError) as e:
            raise ResumeError(f"{path}: unreadable ({str(e).splitlines()[0][:120]})") from None
        if list(a.shape) != f["shape"] or a.dtype.str != f["dtype"] or digest(a) != f["sha256"]:
            raise ResumeError(f"{path}: its contents do not match the digest in record.json")
        if list(a.shape) != f["full_shape"]:  # a replay buffer cut to its filled slots
            pad = [(0, n - m) for n, m in zip(f["full_shape"], a.shape, strict=True)]
            a = np.pad(a, pad)
        arrays[f["name"]] = a
    return arrays, rec


def fill_tree(like, arrays: dict[str, np.ndarray], prefix: str = "state/"):
    """``like``'s structure with the leaves from ``arrays`` (host arrays, local rows)."""
    leaves, treedef = jax.tree_util.tree_flatten_with_path(like)
    out = []
    for path, x in leaves:
        name = prefix + _name(path)
        if name not in arrays:
            raise ResumeError(f"checkpoint: no array {name} (saved by another learner?)")
        out.append(arrays[name])
        if np.shape(out[-1])[1:] != np.shape(x)[1:]:
            raise ResumeError(f"checkpoint: {name} has shape {np.shape(out[-1])}, this run"
                              f" needs {np.shape(x)}")
    return jax.tree_util.tree_unflatten(treedef, out)


def read_state(out_dir: Path, step: int | None = None) -> dict | None:
    """The newest (or ``step``'s) saved state as nested dicts of host arrays, or None."""
    step = latest_step(out_dir) if step is None else step
    if step is None:
        return None
    folder = root(out_dir)
    if not (folder / str(step)).is_dir():
        folder = folder / "process-0"
    arrays, _ = load_step(folder, step)
    tree: dict = {}
    for name, a in arrays.items():
        if not name.startswith("state/"):
            continue
        node = tree
        *parents, leaf = name[len("state/"):].split("/")
        for p in parents:
            node = node.setdefault(p, {})
        node[leaf] = a
    return tree


# --- what must match -----------------------------------------------------------------------
def _flatten(d: Any, prefix: str = "") -> dict[str, Any]:
    if isinstance(d, dict):
        out = {}
        for k, v in d.items():
            out.update(_flatten(v, f"{prefix}.{k}" if prefix else str(k)))
        return out
    return {prefix: d}


def check_same(saved: dict, current: dict, where: Path) -> None:
    """:class:`ResumeError` naming the first field where ``saved`` and ``current`` differ."""
    a, b = _flatten(saved), _flatten(current)
    for key in sorted(set(a) | set(b)):
        if json.dumps(a.get(key)) != json.dumps(b.get(key)):
            raise ResumeError(
                f"--resume: the checkpoint was made with {key} = {a.get(key)!r}, but this"
                f" run has {key} = {b.get(key)!r}; rerun with {key} = {a.get(key)!r} (the"
                f" checkpoint's whole config: {where / RECORD}) or start afresh with"
                " --overwrite")


def code_record(cfg, *built) -> dict[str, str]:
    """``{module: sha256}`` (:func:`corerl_jax.runtime.fingerprint.code_digests`) of what a
    sweep ``built`` and of the modules its config names, which a resume compares: edited
    code would make the results after the stop another system's. What the walk cannot read
    is recorded as such (then only the config is compared)."""
    import sys

    import envs_jax
    from corerl_jax.runtime import fingerprint

    named = [sys.modules.get(path.partition(":")[0]) for path in (cfg.env.name, cfg.prior.kind)
             if envs_jax.is_import_path(path)]
    try:
        return fingerprint.code_digests((*built, [m for m in named if m is not None]))
    except fingerprint.UncacheableError as e:
        return {"(unreadable)": str(e)}


def check_same_code(saved: dict | None, current: dict | None, where: Path) -> None:
    """:class:`ResumeError` naming every module whose code differs from the checkpoint's."""
    if current is None:  # a record without code (a caller that built nothing)
        return
    if saved is None:
        raise ResumeError(f"--resume: the checkpoint {where} records no code fingerprint (an"
                          " older corerl_jax made it), so its code cannot be checked; start"
                          " again with --overwrite or a new --out")
    changed = sorted(k for k in set(saved) | set(current) if saved.get(k) != current.get(k))
    if changed:
        raise ResumeError(f"--resume: the code of {', '.join(changed)} changed since the"
                          f" checkpoint {where} was made, and the results would mix two"
                          " systems; restore that code, or start again with --overwrite or"
                          " a new --out")


def check_layout(out_dir: Path, n_processes: int) -> Path:
    """This run's checkpoint folder; :class:`ResumeError` if another process count made it."""
    base = Path(out_dir) / DIRNAME
    made = len(list(base.glob("process-*"))) if base.is_dir() else 0
    made = made or (1 if steps(base) else 0)
    if made and made != n_processes:
        raise ResumeError(f"--resume: the checkpoints in {base} were made by {made}"
                          f" process(es), this run has {n_processes}; resume with the"
                          " same --num-processes (or start afresh with --overwrite)")
    return base


def damaged_warning(step: int, reason: str) -> str:
    """The one line that reports a damaged checkpoint (its record or its arrays)."""
    return (f"warning: the checkpoint after chunk {step} is corrupt or incomplete ({reason});"
            " trying an older one")


def check_resumable(out_dir: Path | None, record: dict, process: int = 0,
                    n_processes: int = 1, log=print) -> list[int]:
    """Steps whose record matches ``record``, newest first, else :class:`ResumeError`; an
    unreadable record is skipped with :func:`damaged_warning` (arrays: :func:`load_step`)."""
    if out_dir is None:
        raise ResumeError("--resume: needs an output directory")
    check_layout(out_dir, n_processes)
    folder = root(out_dir, process, n_processes)
    found = steps(folder)
    if not found:
        old = folder.is_dir() and any((p / "_CHECKPOINT_METADATA").exists()
                                      for p in folder.iterdir() if p.name.isdigit())
        raise ResumeError(f"--resume: no complete checkpoint in {folder}" + (
            " (its checkpoints were written by an older version, in orbax's format, which"
            " this one does not read; start afresh with --overwrite)" if old else ""))
    readable = []
    for step in found:
        try:
            rec = read_record(folder, step)
        except ResumeError as e:
            log(damaged_warning(step, str(e)))
            continue
        saved = dict(rec.get("record", {}))
        for key in ("process", "n_processes"):
            saved.pop(key, None)
        saved_code = saved.pop("code", None)
        check_same(saved, {k: v for k, v in record.items() if k != "code"}, folder / str(step))
        check_same_code(saved_code, record.get("code"), folder / str(step))
        readable.append(step)
    if not readable:
        raise ResumeError(f"--resume: no readable checkpoint in {folder}")
    return readable
