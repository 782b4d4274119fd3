"""Checkpoint files, integrity, disk errors, the output-folder lock and when to save.

Fast (no sweep compiles): the format is checked on a small state holding a real
``replay.ReplayBuffer``; the sweep-level cases (a corrupt newest checkpoint resumed
identically, a full disk, a busy folder) are in tests/test_sweep.py.
"""

import errno
import json
import os
import subprocess
import sys
import time
import types
from pathlib import Path

import jax.numpy as jnp
import numpy as np
import pytest

from corerl_jax.config import ConfigError
from corerl_jax.learners import replay
from corerl_jax.runtime import checkpoint
from corerl_jax.sweep import outdir

G, CAP = 3, 50


def _state(filled=(7, 12, 3)):
    """A state of G runs: a weight and a replay buffer with ``filled`` slots per run."""
    example = replay.Transition(obs=jnp.zeros(4), u_rl=jnp.zeros(1), u_prior=jnp.zeros(1),
                                action=jnp.zeros(1), reward=jnp.zeros(()),
                                next_obs=jnp.zeros(4), terminated=jnp.zeros(()),
                                lam=jnp.zeros(()))
    rng = np.random.default_rng(0)
    bufs = []
    for n in filled:
        b = replay.init(example, CAP)
        for _ in range(n):
            tr = jax_tree_random(example, rng)
            b = replay.add(b, tr)
        bufs.append(b)
    import jax

    buffer = jax.tree.map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *bufs)
    return {"w": rng.standard_normal((G, 5)).astype(np.float32), "buffer": buffer}


def jax_tree_random(example, rng):
    import jax

    return jax.tree.map(lambda x: jnp.asarray(rng.standard_normal(np.shape(x)), jnp.float32),
                        example)


def _metrics():
    return {"episode_return": np.arange(G * 4, dtype=np.float32).reshape(G, 4)}


def _assert_same(a, b):
    import jax

    la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
    assert len(la) == len(lb)
    for x, y in zip(la, lb, strict=True):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


def test_a_buffer_is_saved_up_to_its_filled_slots_and_restored_whole(tmp_path):
    state = _state()
    checkpoint.save(tmp_path, 1, state, _metrics(), {"a": 1}, keep=2)
    folder = checkpoint.root(tmp_path)
    rec = json.loads((folder / "1" / checkpoint.RECORD).read_text())
    obs = next(f for f in rec["files"] if f["name"].endswith("buffer/data/obs"))
    assert obs["shape"] == [G, 12, 4] and obs["full_shape"] == [G, CAP, 4]  # max filled: 12
    arrays, _ = checkpoint.load_step(folder, 1)
    restored = checkpoint.fill_tree(state, arrays)
    _assert_same(restored, state)  # the unfilled slots are zeros, as saved
    np.testing.assert_array_equal(arrays["metrics/episode_return"], _metrics()["episode_return"])
    # bytes on disk: about the filled part (here 12 of 50 slots), not the capacity
    size = sum(p.stat().st_size for p in (folder / "1").iterdir() if p.suffix == ".npy")
    full = sum(np.asarray(x).nbytes for x in jax_leaves(state))
    assert size < 0.5 * full
    assert checkpoint.read_state(tmp_path)["buffer"]["data"]["obs"].shape == (G, CAP, 4)


def jax_leaves(tree):
    import jax

    return jax.tree.leaves(tree)


@pytest.mark.parametrize("damage", ["flip", "truncate", "delete", "record"])
def test_a_damaged_checkpoint_is_refused_in_one_line_naming_the_file(tmp_path, damage):
    checkpoint.save(tmp_path, 1, _state(), _metrics(), {}, keep=2)
    folder = checkpoint.root(tmp_path)
    largest = max((folder / "1").glob("*.npy"), key=lambda p: p.stat().st_size)
    data = bytearray(largest.read_bytes())
    if damage == "flip":
        mid = len(data) // 2
        data[mid : mid + 64] = bytes(b ^ 0xFF for b in data[mid : mid + 64])
        largest.write_bytes(bytes(data))
    elif damage == "truncate":
        largest.write_bytes(bytes(data[: len(data) // 2]))
    elif damage == "delete":
        largest.unlink()
    else:
        (folder / "1" / checkpoint.RECORD).write_text('{"format": 2, "fil')
    with pytest.raises(checkpoint.ResumeError) as e:
        checkpoint.load_step(folder, 1)
    assert "\n" not in str(e.value)
    assert (largest.name if damage != "record" else "record.json") in str(e.value)


@pytest.mark.parametrize("code", [errno.ENOSPC, errno.EDQUOT, errno.EROFS])
def test_a_full_disk_names_the_path_keeps_older_checkpoints_and_leaves_no_temporary(
        tmp_path, monkeypatch, code):
    checkpoint.save(tmp_path, 1, _state(), _metrics(), {}, keep=2)
    before = sorted(p.name for p in (checkpoint.root(tmp_path) / "1").iterdir())
    calls = []

    def full(path, a):
        calls.append(path)
        if len(calls) == 3:
            raise OSError(code, os.strerror(code), str(path))
        checkpoint.np.save(path, a)

    monkeypatch.setattr(checkpoint, "_write_array", full)
    with pytest.raises(checkpoint.DiskError) as e:
        checkpoint.save(tmp_path, 2, _state(), _metrics(), {}, keep=2)
    msg = e.value.strerror
    assert os.strerror(code) in msg and "checkpoint after chunk 2" in msg
    assert str(calls[-1]) in msg and "\n" not in msg
    folder = checkpoint.root(tmp_path)
    assert sorted(p.name for p in folder.iterdir()) == ["1"]  # no temporary folder
    assert sorted(p.name for p in (folder / "1").iterdir()) == before
    checkpoint.load_step(folder, 1)  # intact


def test_only_the_newest_are_kept_and_temporaries_are_cleaned(tmp_path):
    for step in range(1, 5):
        checkpoint.save(tmp_path, step, _state(), _metrics(), {}, keep=2)
    folder = checkpoint.root(tmp_path)
    assert checkpoint.steps(folder) == [4, 3]
    (folder / ".5.tmp").mkdir()
    (folder / "6.orbax-checkpoint-tmp-123").mkdir()
    assert len(checkpoint.clean_temporary(folder)) == 2
    assert sorted(p.name for p in folder.iterdir()) == ["3", "4"]


def test_resume_refuses_another_process_count_in_one_line(tmp_path):
    for i in range(2):
        checkpoint.Checkpointer(tmp_path, 2, i, 2)
        ck = checkpoint.Checkpointer(tmp_path, 2, i, 2)
        ck.submit(1, _state(), _metrics(), {"x": 1})
        ck.wait()
    with pytest.raises(checkpoint.ResumeError, match=r"made by 2 process\(es\), this run has 1"):
        checkpoint.check_resumable(tmp_path, {"x": 1})
    assert checkpoint.check_resumable(tmp_path, {"x": 1}, 1, 2) == [1]
    with pytest.raises(checkpoint.ResumeError, match=r"x = 1, but this run has x = 2"):
        checkpoint.check_resumable(tmp_path, {"x": 2}, 0, 2)


HOLD = """
import sys, time
from corerl_jax.sweep import outdir
with outdir.locked(sys.argv[1], command="holder"):
    print("held", flush=True)
    time.sleep(60)
"""


def test_a_busy_folder_is_refused_naming_the_holder_and_a_stale_lock_is_taken(tmp_path):
    root = Path(__file__).resolve().parents[1]
    env = {**os.environ, "PYTHONPATH": str(root)}
    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(tmp_path)], env=env,
                              stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(outdir.BusyError) as e, outdir.locked(tmp_path):
            pass
        assert f"pid {holder.pid} on " in str(e.value) and "holder" in str(e.value)
    finally:
        holder.kill()  # SIGKILL: the lock file stays, its flock goes with the process
        holder.wait()
    # a stale lock (its process is gone) is detected and taken over
    (tmp_path / ".lock").write_text(json.dumps({"pid": holder.pid, "host": "x"}))
    with outdir.locked(tmp_path, command="second") as path:
        assert json.loads(path.read_text())["pid"] == os.getpid()
    assert not (tmp_path / ".lock").exists()


def test_the_disk_check_refuses_more_than_the_free_space(tmp_path):
    with pytest.raises(ConfigError, match=r"needs about .* GB of disk \(2 checkpoints"):
        outdir.check_disk(tmp_path, 1 << 62, "2 checkpoints of 1 GB")
    outdir.check_disk(tmp_path, 1, "a byte")


class _Sw:
    def __init__(self, every, minutes):
        from corerl_jax import config as config_lib

        cfg = config_lib.load("tests/configs/tiny.yaml")
        import dataclasses

        self.cfg = dataclasses.replace(cfg, sweep=dataclasses.replace(
            cfg.sweep, checkpoint_every=every, checkpoint_minutes=minutes))
        self.record = {}


def test_a_checkpoint_is_due_by_time_by_count_at_a_stop_and_at_the_end(tmp_path):
    from corerl_jax.sweep.saving import Saver

    now = [0.0]
    by_time = Saver(_Sw(0, 10.0), tmp_path, 0, np.arange(G), clock=lambda: now[0])
    assert by_time.decide(1, 9, False) == (False, False)
    now[0] = 601.0
    assert by_time.decide(2, 9, False) == (True, False)
    by_time.last_time = now[0]
    assert by_time.decide(3, 9, True) == (True, True)  # a stop checkpoints
    assert by_time.decide(9, 9, False) == (True, False)  # and so does the end
    by_count = Saver(_Sw(3, 0.0), tmp_path, 0, np.arange(G), clock=time.monotonic)
    due = []
    for done in range(1, 7):
        due.append(by_count.decide(done, 9, False)[0])
        if due[-1]:
            by_count.last_chunk = done  # as submit() does
    assert due == [False, False, True] * 2
    off = Saver(_Sw(0, 0.0), tmp_path, 0, np.arange(G))
    assert off.decide(9, 9, True) == (False, True)


@pytest.mark.parametrize("name", ["SIGINT", "SIGTERM", "SIGUSR1"])
def test_a_stop_signal_asks_for_a_stop_after_the_chunk_and_the_hint_is_the_command(name,
                                                                                   capsys):
    import signal

    from corerl_jax import cli

    stop = {}
    restore = cli.stop_handlers(stop)
    try:
        os.kill(os.getpid(), getattr(signal, name))
        assert stop == {"signal": getattr(signal, name)}
        assert f"{name}: stopping after the current chunk" in capsys.readouterr().err
        with pytest.raises(KeyboardInterrupt):  # a second signal: abort now
            os.kill(os.getpid(), getattr(signal, name))
    finally:
        restore()
    argv = ["c.yaml", "--out", "runs/a b", "--overwrite", "--seeds", "3"]
    assert cli.resume_command(argv) == ("python -m corerl_jax.sweep c.yaml --out 'runs/a b'"
                                              " --seeds 3 --resume")


def test_a_truncated_record_of_the_newest_checkpoint_is_skipped_with_the_warning_line(
        tmp_path):
    for step in (1, 2):
        checkpoint.save(tmp_path, step, _state(), _metrics(), {"x": 1}, keep=2)
    record = checkpoint.root(tmp_path) / "2" / checkpoint.RECORD
    record.write_text(record.read_text()[:40])  # a write cut short
    logs = []
    assert checkpoint.check_resumable(tmp_path, {"x": 1}, log=logs.append) == [1]
    assert len(logs) == 1 and "\n" not in logs[0]
    assert logs[0].startswith("warning: the checkpoint after chunk 2 is corrupt or incomplete")
    assert "record.json unreadable" in logs[0] and logs[0].endswith("trying an older one")


def _complete(folder):
    return set(checkpoint.steps(folder))


def test_distributed_pruning_keeps_a_step_every_process_holds(tmp_path, monkeypatch):
    """keep = 1; process 0 writes steps 1..3 while process 1 has finished only step 1 (its
    write of step 2 is slow): a process that pruned to ``keep`` after its own write would
    hold only step 3, process 1 only step 1, and no step would be left to resume from."""
    from corerl_jax.sweep import saving

    writers = [checkpoint.Checkpointer(tmp_path, 1, i, 2) for i in range(2)]
    for step in (1, 2, 3):
        writers[0].submit(step, _state(), _metrics(), {})
        writers[0].wait()
    writers[1].submit(1, _state(), _metrics(), {})
    writers[1].wait()
    folders = [w.root for w in writers]
    assert (writers[0].written, writers[1].written) == (3, 1)
    assert _complete(folders[0]) == {1, 2, 3}  # no pruning after a write of several
    # the vote after the next chunk carries each process's newest written step: process 0
    # prunes only steps older than the oldest of them
    monkeypatch.setattr(saving.jax, "process_count", lambda: 2)
    monkeypatch.setattr(saving, "agree", lambda values: np.stack(
        [np.asarray(values, np.int32), np.array([0, 0, writers[1].written], np.int32)]))
    saver = saving.Saver(_Sw(0, 10.0), tmp_path, 0, np.arange(G))  # none due by time
    saver.writer = writers[0]
    assert saver.decide(4, 9, 0) == (False, 0)
    assert _complete(folders[0]) == {1, 2, 3}  # step 1 is the only common one: kept
    writers[1].submit(2, _state(), _metrics(), {})
    writers[1].wait()
    saver.decide(5, 9, 0)
    assert _complete(folders[0]) == {2, 3}
    writers[1].prune(min(w.written for w in writers))  # process 1's own vote
    assert _complete(folders[1]) == {2}
    assert _complete(folders[0]) & _complete(folders[1]) == {2}


def test_a_stop_voted_by_another_process_carries_its_signal(tmp_path, monkeypatch):
    import signal

    from corerl_jax.sweep import saving

    other = [0, 0, 0]
    monkeypatch.setattr(saving.jax, "process_count", lambda: 2)
    monkeypatch.setattr(saving, "agree", lambda values: np.stack(
        [np.asarray(values, np.int32), np.asarray(other, np.int32)]))
    saver = saving.Saver(_Sw(0, 0.0), tmp_path, 0, np.arange(G))  # no checkpoints
    assert saver.decide(1, 9, 0) == (False, 0)
    other[0] = signal.SIGTERM  # the other process got SIGTERM
    assert saver.decide(2, 9, 0) == (False, signal.SIGTERM)
    other[0] = saving.WRITE_FAILED  # the other process could not write an output
    assert saver.decide(3, 9, signal.SIGINT) == (False, saving.WRITE_FAILED)


class _Out:
    """A chunk's output on the device: the host waits for it on first use (``events``)."""

    def __init__(self, data, c, events, on_wait):
        self.data, self.c, self.events, self.on_wait = data, c, events, on_wait

    def block_until_ready(self):
        self.on_wait(self.c)
        return self

    @property
    def addressable_shards(self):
        self.on_wait(self.c)
        self.events.append(("read", self.c))
        return [types.SimpleNamespace(index=(slice(None),), data=self.data)]


def _fake_loop(tmp_path, n_chunks, signal_during=None):
    """The real chunk loop (runner.run_chunks) on a stand-in program: chunk ``c`` adds
    ``c`` to the state; a SIGTERM "arrives" while the host waits for ``signal_during``."""
    import dataclasses
    import signal

    from corerl_jax import config as config_lib
    from corerl_jax import grid as grid_lib
    from corerl_jax.sweep import runner, saving

    cfg = config_lib.load("tests/configs/tiny.yaml")
    cfg = config_lib.validate(dataclasses.replace(cfg, sweep=dataclasses.replace(
        cfg.sweep, episodes=n_chunks, chunk_episodes=1, checkpoint_every=0)))
    vs = grid_lib.variants(cfg)
    g = len(vs) * cfg.sweep.seeds
    plan = types.SimpleNamespace(variants=vs, points=[{}], n_padded=g)
    sw = types.SimpleNamespace(cfg=cfg, plan=plan, chunk=1, n_chunks=n_chunks, hp=None,
                               prior=None, env_data=None, record={}, shared=lambda x: x)
    events, stop, waited = [], {}, set()

    def on_wait(c):
        if c not in waited:
            waited.add(c)
            events.append(("done", c))
            if c == signal_during:
                stop["signal"] = signal.SIGTERM

    def compiled(state, hp, prior, episodes, n_ep, env_data):
        c = int(episodes[0])
        events.append(("dispatch", c))
        metrics = {k: _Out(np.full((g, 1), float(c), np.float32), c, events, on_wait)
                   for k in ("improvement", "diverged")}
        return {"w": state["w"] + c}, metrics

    gathered = {k: np.full((g, n_chunks), np.nan, np.float32) for k in ("improvement",
                                                                        "diverged")}
    saver = saving.Saver(sw, tmp_path, 0, np.arange(g))
    run = lambda: runner.run_chunks(  # noqa: E731
        sw, compiled, {"w": np.zeros(g)}, gathered, 0, saver=saver, progress=False,
        stop_requested=lambda: stop.get("signal", 0))
    return run, events, gathered


def test_a_stop_during_chunk_c_ends_the_sweep_after_chunk_c_with_its_checkpoint(tmp_path):
    import signal

    from corerl_jax.sweep import runner

    run, events, gathered = _fake_loop(tmp_path, 6, signal_during=2)
    with pytest.raises(runner.SweepInterruptedError, match="after chunk 3 of 6") as e:
        run()
    assert (e.value.signal, e.value.saved) == (signal.SIGTERM, True)
    assert [c for kind, c in events if kind == "dispatch"] == [0, 1, 2]  # 3 never queued
    assert checkpoint.latest_step(tmp_path) == 3
    arrays, _ = checkpoint.load_step(checkpoint.root(tmp_path), 3)
    np.testing.assert_array_equal(arrays["state/w"], np.full(len(arrays["state/w"]), 3.0))
    np.testing.assert_array_equal(gathered["improvement"][0, :3], [0, 1, 2])


def test_without_a_stop_the_next_chunk_is_queued_before_the_host_reads_the_last(tmp_path):
    run, events, gathered = _fake_loop(tmp_path, 4)
    run()
    for c in range(3):  # the host's work on chunk c overlaps chunk c + 1 on the device
        assert events.index(("done", c)) < events.index(("dispatch", c + 1))
        assert events.index(("dispatch", c + 1)) < events.index(("read", c))
    np.testing.assert_array_equal(gathered["improvement"][0], [0, 1, 2, 3])
    assert checkpoint.latest_step(tmp_path) == 4  # the end's checkpoint
