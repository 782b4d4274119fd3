"""``--distributed``: two processes on this machine give the results of one process.

Two sweep processes (coordinator on 127.0.0.1, one CPU device each) run the tiny grid
through ``jax.distributed``; process 0 merges the shards. The same grid in ONE process
split over two host devices runs the same per-device program on the same rows, so the
merged ``results.csv`` must be byte-identical. About 1-2 minutes on 2 cores (three
compiles), hence marked ``slow`` and ``cli``: ``python -m pytest -q -m cli
tests/test_distributed.py``.
"""

import os
import socket
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from corerl_jax import results
from corerl_jax import sweep as sweep_lib

ROOT = Path(__file__).resolve().parents[1]
TINY = "tests/configs/tiny.yaml"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _env() -> dict:
    return {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "JAX_PLATFORMS")}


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
                cwd=ROOT, env=_env(), stdout=f, stderr=subprocess.STDOUT))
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
                       env=_env(), capture_output=True, text=True, timeout=600, check=False)
    assert r.returncode == 0, r.stderr
    assert (dist / "results.csv").read_bytes() == (single / "results.csv").read_bytes()
    with np.load(dist / "probes.npz") as a, np.load(single / "probes.npz") as b:
        np.testing.assert_array_equal(a["probe_u_mix"], b["probe_u_mix"])
    cols = results.read_csv(dist / "results.csv")
    assert len(cols["episode"]) == 3 * 2 * 6  # 3 variants x 2 seeds x 6 episodes


def test_distributed_refuses_resume_and_stray_flags(tmp_path, capsys):
    assert sweep_lib.main([TINY, "--out", str(tmp_path), "--distributed", "--resume"]) == 2
    assert "not supported with --distributed" in capsys.readouterr().err
    assert sweep_lib.main([TINY, "--out", str(tmp_path), "--process-id", "1"]) == 2
    assert "need --distributed" in capsys.readouterr().err
