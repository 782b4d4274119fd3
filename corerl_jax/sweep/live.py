"""A running sweep's outputs, updated after every chunk: results.csv, progress.json, trackers.

results.csv is rewritten atomically, only while rewrites take at most
``1 / REWRITE_BUDGET`` of the time; ``meta.json``, written last, marks a finished sweep.
A failed write is a ``DiskError``, and the loop stops at the next chunk with a checkpoint.
"""

from __future__ import annotations

import contextlib
import json
import time
import types
from pathlib import Path

import numpy as np

from corerl_jax.outputs import results
from corerl_jax.runtime import atomic
from corerl_jax.sweep.rows import result_columns

PROGRESS_FILE = "progress.json"
REWRITE_BUDGET = 20  # rewrite results.csv at most once per 20 rewrite-durations (<= 5 %)


@contextlib.contextmanager
def writing(path: Path, what: str):
    """An OSError in the block as a one-line DiskError naming the file."""
    try:
        yield
    except OSError as e:
        from corerl_jax.runtime import checkpoint

        if isinstance(e, checkpoint.DiskError):
            raise
        named = e.filename and not Path(e.filename).name.startswith(f".{Path(path).name}.")
        raise checkpoint.disk_error(e, Path(e.filename if named else path), what) from None


def new_metrics(sw, gathered: dict, e0: int, e1: int) -> dict:
    """Episodes ``e0..e1`` of ``gathered`` as ``[K * V, S, e1 - e0]``."""
    plan, seeds = sw.plan, sw.cfg.sweep.seeds
    n_cells = len(plan.points) * len(plan.variants)
    out = {k: v[: plan.n_runs, e0:e1].reshape(n_cells, seeds, e1 - e0, *v.shape[2:])
           for k, v in gathered.items() if k in sw.agent.metric_names}
    # once diverged, a run stays flagged (a prefix maximum: episodes before e0 count too)
    div = np.maximum.accumulate(np.nan_to_num(gathered["diverged"][: plan.n_runs, :e1]), axis=1)
    out["diverged"] = div[:, e0:e1].reshape(n_cells, seeds, e1 - e0)
    return out


class Relay:
    """Under ``--distributed``: each chunk's rows of every process, allgathered to process 0."""

    def __init__(self, rows: np.ndarray):
        import jax
        from jax.experimental import multihost_utils

        self.allgather = multihost_utils.process_allgather
        self.rows, self.is_zero = np.asarray(rows), jax.process_index() == 0
        self.n = int(np.max(self.allgather(np.int32(len(rows)))))  # pad to the same shape
        self.all_rows = self.allgather(self._pad(self.rows, -1))  # [P, n]

    def _pad(self, x: np.ndarray, fill) -> np.ndarray:
        out = np.full((self.n, *x.shape[1:]), fill, x.dtype)
        out[: len(x)] = x
        return out

    def fill(self, gathered: dict, e0: int, e1: int) -> None:
        """Episodes ``e0..e1`` of every process's rows into process 0's ``gathered``."""
        if e1 <= e0:
            return
        got = self.allgather({k: self._pad(v[self.rows, e0:e1], np.nan)
                              for k, v in gathered.items()})
        if not self.is_zero:
            return
        for p, rows in enumerate(np.asarray(self.all_rows)):
            keep = rows >= 0
            for k, v in got.items():
                gathered[k][rows[keep], e0:e1] = np.asarray(v[p])[keep]

    def chunk_done(self, c: int, gathered: dict, chunk: int) -> None:
        """Chunk ``c``'s rows to process 0."""
        self.fill(gathered, c * chunk, (c + 1) * chunk)


class Follower:
    """A process other than 0 under ``--distributed``: it only relays its rows."""

    def __init__(self, sw, relay: Relay):
        self.sw, self.relay = sw, relay

    def chunk_done(self, c: int, gathered: dict) -> None:
        """:meth:`LiveOutputs.chunk_done`, for process 0's outputs."""
        self.relay.chunk_done(c, gathered, self.sw.chunk)

    def close(self, status: str = "KILLED", wait: bool = True) -> None:
        """Nothing to close: process 0 writes the outputs."""

    def finish(self, records: list[dict]) -> None:
        """Nothing to finish: process 0 writes the outputs."""


class LiveOutputs:
    """results.csv, progress.json and the trackers in ``out_dir``, from chunk ``start`` on."""

    def __init__(self, sw, out_dir: Path, gathered: dict, start: int, trackers=None,
                 relay: Relay | None = None):
        self.sw, self.out_dir, self.trackers, self.relay = sw, Path(out_dir), trackers, relay
        self.n_ep = sw.cfg.sweep.episodes
        self.lines: list[list[str]] = [[] for _ in range(sw.plan.n_runs)]
        self.header: str | None = None
        self.done = 0  # episodes formatted
        self.written = 0  # episodes in results.csv (its rewrite is rate-limited)
        self.t0, self.start = time.perf_counter(), start
        self.next_write, self.write_seconds = 0.0, 0.0
        # running now: an earlier sweep's meta.json (--overwrite) would say "finished"
        with writing(self.out_dir / "meta.json", "removing the earlier one"):
            (self.out_dir / "meta.json").unlink(missing_ok=True)
        self._add(gathered, min(start * sw.chunk, self.n_ep))

    def _add(self, gathered: dict, e1: int) -> None:
        """Format episodes ``self.done..e1`` and hand each backend those it has not had."""
        e0 = self.done
        if e1 <= e0:
            return
        metrics = new_metrics(self.sw, gathered, e0, e1)
        if self.trackers is not None:
            with writing(self.out_dir / "trackers.json", "the trackers"):
                self.trackers.log_episodes(metrics, e0)
        view = types.SimpleNamespace(cfg=self.sw.cfg, variants=self.sw.plan.variants,
                                     points=self.sw.plan.points, metrics=metrics)
        lines = results.csv_lines(result_columns(view, first_episode=e0), where="results.csv")
        self.header, n = lines[0], e1 - e0
        for r, run_lines in enumerate(self.lines):
            run_lines.extend(lines[1 + r * n: 1 + (r + 1) * n])
        self.done = e1

    def chunk_done(self, c: int, gathered: dict) -> None:
        """After chunk ``c`` is in ``gathered``: new rows, progress.json, maybe results.csv."""
        chunk = self.sw.chunk
        if self.relay is not None:
            self.relay.chunk_done(c, gathered, chunk)
        self._add(gathered, min((c + 1) * chunk, self.n_ep))
        last = c + 1 >= self.sw.n_chunks
        now = time.perf_counter()
        if last or now >= self.next_write:
            self.write_results()
            self.next_write = time.perf_counter() + REWRITE_BUDGET * self.write_seconds
        self.write_progress(c + 1)

    def write_results(self) -> Path:
        """Rewrite results.csv with every formatted row (atomically); times the rewrite."""
        t = time.perf_counter()
        lines = [self.header or "", *(ln for run in self.lines for ln in run)]
        path = self.out_dir / results.RESULTS_FILENAME
        with writing(path, "the live results"):
            atomic.atomic_write(path, lambda f: f.writelines(lines))
        self.write_seconds = time.perf_counter() - t
        self.written = self.done
        return path

    def write_progress(self, chunks_done: int) -> Path:
        """progress.json: chunks run, episodes in results.csv, env steps/s and the ETA."""
        sw = self.sw
        elapsed = time.perf_counter() - self.t0
        ran = min(chunks_done * sw.chunk, self.n_ep) - min(self.start * sw.chunk, self.n_ep)
        steps = sw.plan.n_runs * ran * sw.env.episode_steps
        rate = steps / elapsed if elapsed > 0 else 0.0
        left = sw.plan.n_runs * (self.n_ep - self.done) * sw.env.episode_steps
        record = {
            "chunks_done": chunks_done, "chunks": sw.n_chunks,
            "episodes_done": self.written, "episodes": self.n_ep,
            "runs": sw.plan.n_runs, "elapsed_seconds": round(elapsed, 3),
            "env_steps_per_second": round(rate, 1),
            "eta_seconds": round(left / rate, 1) if rate > 0 else None,
            "results_write_seconds": round(self.write_seconds, 4),
        }
        text = json.dumps(record, indent=1)
        with writing(self.out_dir / PROGRESS_FILE, "the progress"):
            return atomic.atomic_write(self.out_dir / PROGRESS_FILE, lambda f: f.write(text))

    def close(self, status: str = "KILLED", wait: bool = True) -> None:
        """The sweep stopped early: results.csv so far, the trackers' runs ended as ``status``."""
        try:
            if self.header is not None:
                self.write_results()
        finally:  # the trackers are closed even when results.csv cannot be written
            if self.trackers is not None:
                with writing(self.out_dir / "trackers.json", "the trackers"):
                    self.trackers.close(status, wait=wait)

    def finish(self, records: list[dict]) -> None:
        """The sweep's summary to the trackers."""
        if self.trackers is not None:
            with writing(self.out_dir / "trackers.json", "the trackers"):
                self.trackers.finish(records)
