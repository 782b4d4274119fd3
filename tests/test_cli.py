"""The one launcher: ``corerl-sweep`` and ``python -m corerl_jax.sweep`` are the same run."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TINY = "tests/configs/tiny.yaml"


def _clean_env():
    # as a user's shell: without the test session's XLA_FLAGS and the log level that
    # importing jax sets in this process (TF_CPP_MIN_LOG_LEVEL=1)
    return {k: v for k, v in os.environ.items()
            if k not in ("XLA_FLAGS", "TF_CPP_MIN_LOG_LEVEL")}


def test_importing_the_launcher_and_the_sweep_package_imports_no_jax():
    # jax reads XLA_FLAGS once, when it starts: the host devices must be set before it
    code = ("import sys, corerl_jax.cli, corerl_jax.sweep;"
            " print(sorted(m for m in ('jax', 'brax', 'mujoco') if m in sys.modules))")
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=_clean_env(),
                         capture_output=True, text=True, timeout=120, check=True)
    assert res.stdout.split()[-1] == "[]"


def test_prepare_process_sets_one_host_device_per_core_before_jax(monkeypatch):
    code = ("import os, sys; from corerl_jax.cli import prepare_process;"
            " prepare_process(['x.yaml', '--host-devices', '3']); import jax;"
            " print(len(jax.devices()), os.environ['TF_CPP_MIN_LOG_LEVEL'])")
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=_clean_env(),
                         capture_output=True, text=True, timeout=120, check=True)
    assert res.stdout.split()[-2:] == ["3", "3"]


def _console_script() -> str:
    path = shutil.which("corerl-sweep", path=str(Path(sys.executable).parent))
    assert path, "the corerl-sweep script is missing: install the package (pip install -e .)"
    return path


@pytest.mark.cli
def test_console_script_and_module_give_the_same_devices_and_results(tmp_path):
    outs = {}
    for name, launcher in (("module", [sys.executable, "-m", "corerl_jax.sweep"]),
                           ("script", [_console_script()])):
        out = tmp_path / name
        res = subprocess.run([*launcher, TINY, "--out", str(out), "--no-progress",
                              "--no-figures", "--no-compile-cache"], cwd=ROOT,
                             env=_clean_env(), capture_output=True, text=True, timeout=600,
                             check=False)
        assert res.returncode == 0, res.stderr[-2000:]
        assert "Assume version compatibility" not in res.stderr  # XLA's C++ log is off
        outs[name] = out
    devices = [json.loads((o / "meta.json").read_text())["device"] for o in outs.values()]
    assert devices[0] == devices[1] and devices[0]["used"] == min(2, os.cpu_count())
    assert ((outs["module"] / "results.csv").read_bytes()
            == (outs["script"] / "results.csv").read_bytes())
