"""``--distributed``: two processes on this machine give the results of one process.

Two sweep processes (coordinator on 127.0.0.1, one CPU device each) run the tiny grid
through ``jax.distributed``; process 0 merges the shards. The same grid in ONE process
split over two host devices runs the same per-device program on the same rows, so the
merged ``results.csv`` must be byte-identical, also after both processes are killed
with SIGKILL after a checkpoint and resumed (each process saves its own rows). A few
minutes on 2 cores (several compiles), hence marked ``slow`` and ``cli``: ``python -m
pytest -q -m cli tests/test_distributed.py``.
"""

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from corerl_jax import sweep as sweep_lib
from corerl_jax.outputs import results
from corerl_jax.runtime import checkpoint

ROOT = Path(__file__).resolve().parents[1]
TINY = "tests/configs/tiny.yaml"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env(processes: int) -> dict:
    """The sweep's environment: the session's XLA cache, one sub-folder per process count.

    jax's persistent cache does not key on the process count, and a program compiled for
    two processes, loaded into one process with two host devices, fails to run
    ("Function ... not found"): the two kinds never share a folder (compile_cache.enable
    does the same for a user's default folder).
    """
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "JAX_PLATFORMS")}
    if env.get("JAX_COMPILATION_CACHE_DIR"):
        env["JAX_COMPILATION_CACHE_DIR"] = str(
            Path(env["JAX_COMPILATION_CACHE_DIR"]) / f"processes-{processes}")
    return env


def _sweep(*args) -> list[str]:
    return [sys.executable, "-m", "corerl_jax.sweep", TINY, "--no-progress", "--no-figures",
            *args]


@pytest.mark.slow
@pytest.mark.cli
def test_two_processes_merge_to_the_single_process_results(tmp_path):
    port = _free_port()
    dist = tmp_path / "dist"
    logs = [tmp_path / f"p{i}.log" for i in range(2)]
    procs = []
    for i in range(2):
        with logs[i].open("w") as f:
            procs.append(subprocess.Popen(
                _sweep("--out", str(dist), "--host-devices", "1", "--distributed",
                       "--coordinator", f"127.0.0.1:{port}", "--num-processes", "2",
                       "--process-id", str(i)),
                cwd=ROOT, env=_env(2), stdout=f, stderr=subprocess.STDOUT))
    try:
        codes = [p.wait(timeout=600) for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
    assert codes == [0, 0], "\n".join(log.read_text() for log in logs)
    out0, out1 = (log.read_text() for log in logs)
    assert "on 2 cpu device(s) of 2 processes" in out0
    assert "process 1: wrote" in out1
    assert sorted(p.name for p in (dist / sweep_lib.SHARD_DIR).iterdir()) == [
        "process-0.npz", "process-1.npz"]

    single = tmp_path / "single"
    r = subprocess.run(_sweep("--out", str(single), "--host-devices", "2"), cwd=ROOT,
                       env=_env(1), capture_output=True, text=True, timeout=600, check=False)
    assert r.returncode == 0, r.stderr
    assert (dist / "results.csv").read_bytes() == (single / "results.csv").read_bytes()
    with np.load(dist / "probes.npz") as a, np.load(single / "probes.npz") as b:
        np.testing.assert_array_equal(a["probe_u_mix"], b["probe_u_mix"])
    cols = results.read_csv(dist / "results.csv")
    assert len(cols["episode"]) == 3 * 2 * 6  # 3 variants x 2 seeds x 6 episodes


def _start_pair(tmp_path, dist, port, *extra, tag=""):
    procs = []
    for i in range(2):
        with (tmp_path / f"p{i}{tag}.log").open("w") as f:
            procs.append(subprocess.Popen(
                _sweep("--out", str(dist), "--host-devices", "1", "--distributed",
                       "--coordinator", f"127.0.0.1:{port}", "--num-processes", "2",
                       "--process-id", str(i), "--checkpoint-every", "1", *extra),
                cwd=ROOT, env=_env(2), stdout=f, stderr=subprocess.STDOUT))
    return procs


def _wait_pair(procs, tmp_path, tag="", timeout=600):
    """``(exit codes, log texts)`` of a pair from :func:`_start_pair`; a process still
    running at ``timeout`` (or after an error) is killed."""
    try:
        codes = [p.wait(timeout=timeout) for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
    return codes, [(tmp_path / f"p{i}{tag}.log").read_text() for i in range(2)]


@pytest.mark.slow
@pytest.mark.cli
def test_two_processes_killed_after_a_checkpoint_resume_to_the_single_process_results(
        tmp_path, capsys):
    dist = tmp_path / "dist"
    procs = _start_pair(tmp_path, dist, _free_port())
    try:
        deadline = time.monotonic() + 600
        folders = [dist / "checkpoints" / f"process-{i}" for i in range(2)]
        while not all((f / "2" / "record.json").is_file() for f in folders):
            assert time.monotonic() < deadline, "no checkpoint 2 on both processes"
            assert all(p.poll() is None for p in procs), "a process ended before checkpoint 2"
            time.sleep(0.05)
    finally:
        for p in procs:
            p.kill()  # SIGKILL, as a node failure would
            p.wait()
    assert not (dist / "meta.json").exists()  # results.csv: the live rows, unfinished
    # one process cannot resume what two made: one line, before compiling
    assert sweep_lib.main([TINY, "--out", str(dist), "--resume", "--no-progress"]) == 2
    assert "made by 2 process(es), this run has 1" in capsys.readouterr().err
    procs = _start_pair(tmp_path, dist, _free_port(), "--resume", tag="-resumed")
    codes, logs = _wait_pair(procs, tmp_path, tag="-resumed")
    assert codes == [0, 0], "\n".join(logs)
    assert all("resumed from the checkpoint after chunk" in log for log in logs)
    single = tmp_path / "single"
    r = subprocess.run(_sweep("--out", str(single), "--host-devices", "2"), cwd=ROOT,
                       env=_env(1), capture_output=True, text=True, timeout=600, check=False)
    assert r.returncode == 0, r.stderr
    assert (dist / "results.csv").read_bytes() == (single / "results.csv").read_bytes()


def test_distributed_stray_flags_are_refused(tmp_path, capsys):
    assert sweep_lib.main([TINY, "--out", str(tmp_path), "--process-id", "1"]) == 2
    assert "need --distributed" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.cli
def test_two_processes_give_process_0_trackers_and_live_files_for_every_run(tmp_path):
    """--log with --distributed: process 0 logs every run (its own rows and those relayed
    by process 1 after each chunk), and keeps progress.json and results.csv current."""
    pytest.importorskip("tensorboard")
    pytest.importorskip("mlflow")
    from mlflow.tracking import MlflowClient
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    dist = tmp_path / "dist"
    procs = _start_pair(tmp_path, dist, _free_port(), "--log", "tensorboard,mlflow")
    codes, logs = _wait_pair(procs, tmp_path)
    assert codes == [0, 0], "\n".join(logs)
    final = results.read_csv(dist / "results.csv")
    names = sorted(p.name for p in (dist / "tensorboard").iterdir())
    assert names == sorted(f"{v}_seed{s}" for v in ("lam=0", "lam=4", "adaptive")
                           for s in (0, 1))
    for name in names:  # process 1's rows too, with the values of the merged results.csv
        variant, seed = name.rsplit("_seed", 1)
        acc = EventAccumulator(str(dist / "tensorboard" / name), size_guidance={"scalars": 0})
        acc.Reload()
        rows = (final["variant"] == variant) & (final["seed"] == int(seed))
        points = acc.Scalars("episode_return")
        assert [p.step for p in points] == list(range(6)), name
        np.testing.assert_allclose([p.value for p in points], final["episode_return"][rows],
                                   rtol=1e-6)
    client = MlflowClient(tracking_uri=f"sqlite:///{dist / 'mlflow.db'}")
    runs = client.search_runs([client.get_experiment_by_name("corerl_jax").experiment_id])
    assert sorted(r.info.run_name for r in runs) == names
    assert {r.info.status for r in runs} == {"FINISHED"}
    for r in runs:
        steps = [m.step for m in client.get_metric_history(r.info.run_id, "improvement")]
        assert sorted(steps) == list(range(6)), r.info.run_name
    import json

    progress = json.loads((dist / "progress.json").read_text())
    assert (progress["episodes_done"], progress["runs"]) == (6, 6)



@pytest.mark.slow
@pytest.mark.cli
def test_sigterm_to_one_process_stops_both_with_its_code_and_both_say_how_to_resume(
        tmp_path):
    import signal

    dist = tmp_path / "dist"
    procs = _start_pair(tmp_path, dist, _free_port(), "--episodes", "40")
    try:
        deadline = time.monotonic() + 600
        folders = [dist / "checkpoints" / f"process-{i}" for i in range(2)]
        while not all((f / "1" / "record.json").is_file() for f in folders):
            assert time.monotonic() < deadline, "no checkpoint 1 on both processes"
            assert all(p.poll() is None for p in procs), "a process ended before checkpoint 1"
            time.sleep(0.05)
        procs[1].send_signal(signal.SIGTERM)  # process 0 gets no signal
        codes = [p.wait(timeout=300) for p in procs]
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
    logs = [(tmp_path / f"p{i}.log").read_text() for i in range(2)]
    assert codes == [128 + signal.SIGTERM] * 2, "\n".join(logs)
    for i, log in enumerate(logs):
        assert "Resume with:" in log and f"--process-id {i}" in log.split("Resume with:")[1]
    steps = [set(checkpoint.steps(f)) for f in folders]
    assert steps[0] & steps[1] and max(steps[0]) == max(steps[1]) < 40  # the same stop
    procs = _start_pair(tmp_path, dist, _free_port(), "--episodes", "40", "--resume",
                        tag="-resumed")
    codes, logs = _wait_pair(procs, tmp_path, tag="-resumed")
    assert codes == [0, 0], "\n".join(logs)
    assert len(results.read_csv(dist / "results.csv")["episode"]) == 3 * 2 * 40
