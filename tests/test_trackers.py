"""Trackers cannot take a sweep down (corerl_jax/sweep/delivery.py, tracker_checks.py).

A tracker that cannot work at the start is one line and exit 2 before anything compiles;
a server lost while the sweep runs costs points, never the sweep's time or its checkpoint;
a tracker added on a resume gets the earlier episodes. Servers are stood in for by
sockets on 127.0.0.1 only: a port nothing listens on (refused at once) and a socket
that accepts and never answers (a hang), each bounded in time.
"""

import contextlib
import json
import socket
import threading
import time

import numpy as np
import pytest

from corerl_jax import sweep as sweep_lib
from corerl_jax.config import ConfigError
from corerl_jax.sweep import delivery, tracker_checks, trackers
from tests.test_live import TINY, _summary_records, _tb_scalars, fake_sweep, stack_metrics


def _closed_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]  # closed again: a connection is refused at once


@contextlib.contextmanager
def _silent_server():
    """A socket on 127.0.0.1 that accepts connections and never answers."""
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    s.listen(64)
    try:
        yield f"http://127.0.0.1:{s.getsockname()[1]}"
    finally:
        s.close()


def _main_fails_before_compiling(args, capsys) -> str:
    code = sweep_lib.main([TINY, "--no-progress", "--no-figures", *args])
    out = capsys.readouterr()
    assert code == 2, out.out + out.err
    assert "compile" not in out.out, out.out  # refused before anything compiled
    lines = out.err.strip().splitlines()
    assert len(lines) == 1, out.err
    return lines[0]


def test_a_dead_mlflow_server_is_one_line_and_exit_2_before_compiling(tmp_path, monkeypatch,
                                                                       capsys):
    uri = f"http://127.0.0.1:{_closed_port()}"
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    t = time.monotonic()
    line = _main_fails_before_compiling(["--out", str(tmp_path / "o"), "--log", "mlflow"],
                                        capsys)
    assert time.monotonic() - t < 60  # not MLflow's minutes of retries
    assert line.startswith("error: sweep.log: mlflow:") and uri in line
    assert "does not answer" in line and "refused" in line.lower()
    assert not (tmp_path / "o").exists()  # the empty folder it made is gone again
    kept = tmp_path / "old" / "checkpoints" / "3" / "record.json"
    kept.parent.mkdir(parents=True)
    kept.write_text("{}")
    _main_fails_before_compiling(["--out", str(tmp_path / "old"), "--log", "mlflow",
                                  "--overwrite"], capsys)
    assert kept.is_file()  # --overwrite removed nothing: the trackers were refused first


def test_a_hanging_mlflow_server_is_refused_within_the_probe_time(monkeypatch):
    with _silent_server() as uri:
        t = time.monotonic()
        with pytest.raises(ConfigError, match=r"does not answer \(no answer within 1 s\)"):
            tracker_checks.probe_server(uri + "/health", f"MLflow's tracking URI {uri}",
                                        timeout=1.0)
        assert time.monotonic() - t < 10


def test_an_mlflow_file_store_is_one_line_and_exit_2_before_compiling(tmp_path, monkeypatch,
                                                                      capsys):
    monkeypatch.setenv("MLFLOW_TRACKING_URI", f"file://{tmp_path / 'mlruns'}")
    monkeypatch.delenv("MLFLOW_ALLOW_FILE_STORE", raising=False)
    line = _main_fails_before_compiling(["--out", str(tmp_path / "o"), "--log", "mlflow"],
                                        capsys)
    assert "is a file store, which MLflow 3 refuses" in line and "sqlite:///" in line


def test_mlflow_3_does_refuse_a_file_store(tmp_path, monkeypatch):
    """The premise of the check above, from MLflow itself."""
    pytest.importorskip("mlflow")
    from mlflow.tracking import MlflowClient

    monkeypatch.delenv("MLFLOW_ALLOW_FILE_STORE", raising=False)
    with pytest.raises(Exception, match=r"(?i)file"):
        MlflowClient(tracking_uri=f"file://{tmp_path / 'mlruns'}").search_experiments()


def test_an_unwritable_tensorboard_folder_is_one_line_and_exit_2_before_compiling(
        tmp_path, monkeypatch, capsys):
    # procfs takes no new folder, not even from root (who ignores permission bits)
    monkeypatch.setattr(trackers, "TB_DIR", "/proc/corerl-jax-tensorboard")
    line = _main_fails_before_compiling(["--out", str(tmp_path / "o"), "--log",
                                         "tensorboard"], capsys)
    assert line.startswith("error: sweep.log: tensorboard cannot write to /proc/corerl-jax")


class _Blocking:
    """A stand-in writer whose calls wait for ``go`` and fail while ``down``."""

    def __init__(self):
        self.go, self.down, self.calls, self.closed = threading.Event(), False, [], None

    def open(self, runs, state):
        return {"opened": True}

    def log(self, i, metrics, first_episode):
        self.go.wait(timeout=30)
        if self.down:
            raise ConnectionError("the server went away")
        self.calls.append((i, first_episode))

    def close(self, status):
        self.closed = status


def test_a_stalled_tracker_never_holds_the_chunk_loop_and_its_losses_are_counted(
        monkeypatch):
    logs = []
    monkeypatch.setattr(delivery, "RETRY_SECONDS", 0.0)
    monkeypatch.setattr(delivery, "STALL_SECONDS", 0.5)
    w = _Blocking()
    ch = delivery.Channel("mlflow", background=True, log=logs.append)
    ch.open(w.open, [], None)
    t = time.monotonic()
    for chunk in range(50):  # the writer is stuck: every call returns at once anyway
        ch.call(w.log, 0, {}, chunk, points=3)
        ch.mark(chunk + 1)
    assert time.monotonic() - t < 0.5
    w.down = True
    w.go.set()  # the first calls fail: one warning, the rest still tried (RETRY_SECONDS 0)
    deadline = time.monotonic() + 10
    while ch.logged < 50 and time.monotonic() < deadline:
        time.sleep(0.01)
    assert ch.logged == 50 and ch.failed == 150
    w.down = False  # back again: its points arrive
    ch.call(w.log, 0, {}, 50, points=3)
    ch.call(w.close, "KILLED", always=True)
    lost = ch.close()
    assert w.calls == [(0, 50)] and w.closed == "KILLED"
    assert lost == 150 and len(logs) == 1 and "the server went away" in logs[0]
    assert ch.report(lost).startswith("warning: mlflow: 150 of 153 points were not delivered")


def test_closing_gives_up_on_a_call_that_never_returns(monkeypatch):
    monkeypatch.setattr(delivery, "STALL_SECONDS", 0.5)
    w = _Blocking()  # never released
    ch = delivery.Channel("mlflow", background=True, log=lambda *_: None)
    ch.open(w.open, [], None)
    ch.call(w.log, 0, {}, 0, points=4)
    ch.call(w.log, 0, {}, 1, points=4)
    t = time.monotonic()
    assert ch.close() == 8  # the call in flight and the one behind it
    assert time.monotonic() - t < 5
    w.go.set()


def test_a_full_queue_drops_points_and_counts_them(monkeypatch):
    monkeypatch.setattr(delivery, "MAX_QUEUED_POINTS", 10)
    w = _Blocking()
    ch = delivery.Channel("mlflow", background=True, log=lambda *_: None)
    ch.open(w.open, [], None)
    for e in range(5):
        ch.call(w.log, 0, {}, e, points=4)  # 4 + 4 fit, the next three do not
    assert ch.dropped == 12
    w.go.set()
    assert ch.close() == 12 and len(w.calls) == 2


def _mlflow_env(monkeypatch, uri):
    pytest.importorskip("mlflow")
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    monkeypatch.setenv("MLFLOW_HTTP_REQUEST_MAX_RETRIES", "0")
    monkeypatch.setenv("MLFLOW_HTTP_REQUEST_TIMEOUT", "1")


@pytest.mark.parametrize("server", ["refused", "hanging"])
def test_a_lost_mlflow_server_costs_points_not_time(tmp_path, monkeypatch, server):
    """Real MLflow client calls, the server gone after the checks: each chunk's logging
    returns at once, and the end says how many points did not arrive."""
    monkeypatch.setattr(delivery, "STALL_SECONDS", 3.0)
    sw, full = fake_sweep(adaptive=False, log=("mlflow",))
    stacked = stack_metrics(sw, full)
    lines = []
    with _silent_server() as hanging:
        _mlflow_env(monkeypatch, hanging if server == "hanging"
                    else f"http://127.0.0.1:{_closed_port()}")
        t = time.monotonic()
        tr = trackers.Trackers(sw.cfg, sw.plan, tmp_path, resume=False, log=lines.append)
        for e0 in range(0, 7, 2):
            tr.log_episodes({k: v[..., e0:e0 + 2] for k, v in stacked.items()}, e0)
        assert time.monotonic() - t < 5  # imports included; no network wait
        tr.finish(_summary_records(sw))
        assert time.monotonic() - t < 30
    total = 4 * 6 * 7 + 4 * len(trackers.SUMMARY_NAMES)  # runs x metrics x episodes + summary
    assert any(f"{total:,} of {total:,} points were not delivered" in ln for ln in lines), lines
    saved = json.loads((tmp_path / "trackers.json").read_text())
    assert "mlflow" not in saved["backends"]  # never opened: a resume opens it anew


def test_a_tracker_added_on_a_resume_gets_the_episodes_before_the_checkpoint(tmp_path):
    pytest.importorskip("tensorboard")
    from corerl_jax.sweep import live

    sw, full = fake_sweep(adaptive=False)  # the first session logs to no tracker
    gathered = {k: np.full_like(v, np.nan) for k, v in full.items()}
    for k in gathered:  # a checkpoint after chunk 2 of 4 holds episodes 0..3
        gathered[k][:, :4] = full[k][:, :4]
    sw2, _ = fake_sweep(adaptive=False, log=("tensorboard",))
    out = live.LiveOutputs(sw2, tmp_path, gathered, start=2, trackers=trackers.Trackers(
        sw2.cfg, sw2.plan, tmp_path, resume=True))
    for c in (2, 3):
        for k in gathered:
            gathered[k][:, c * 2:(c + 1) * 2] = full[k][:, c * 2:(c + 1) * 2]
        out.chunk_done(c, gathered)
    out.finish(_summary_records(sw2))
    stacked = stack_metrics(sw, full)
    _, points = _tb_scalars(tmp_path / "tensorboard" / "lam=4_seed1", "improvement")
    assert [s for s, _ in points] == list(range(7))
    np.testing.assert_allclose([v for _, v in points], stacked["improvement"][1, 1], rtol=1e-6)
    assert json.loads((tmp_path / "trackers.json").read_text())["logged"] == {"tensorboard": 7}


def test_an_older_trackers_json_resumes_each_of_its_backends():
    assert trackers.saved_progress({"logged": 4, "backends": {"tensorboard": {}}}) == (
        {"tensorboard": {}}, {"tensorboard": 4})
    assert trackers.saved_progress(None) == ({}, {})
