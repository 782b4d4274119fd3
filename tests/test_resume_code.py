"""A resume never mixes two systems: the checkpoint records the code of the env, the
prior and every module of the user's own, and a resume with other code is refused in
one line that names the modules and how to start again.

The user's system is tests/byo_system.py copied into a module of its own; a new process
is simulated by importing that module afresh."""

import importlib
import subprocess
import sys
import uuid
from pathlib import Path

import numpy as np
import pytest
import yaml

from corerl_jax import config as config_lib
from corerl_jax import sweep as sweep_lib
from corerl_jax.runtime import checkpoint

ROOT = Path(__file__).resolve().parents[1]
SOURCE = (ROOT / "tests" / "byo_system.py").read_text()
DEFAULT = "    mass: float = 1.0  # kg"
assert DEFAULT in SOURCE


def _module(folder: Path, name: str, mass: str = "1.0"):
    """The user's system as module ``name`` in ``folder``, with ``Params.mass`` defaulting
    to ``mass``, imported afresh (as a new process would)."""
    (folder / f"{name}.py").write_text(SOURCE.replace(DEFAULT, f"    mass: float = {mass}"))
    sys.modules.pop(name, None)
    importlib.invalidate_caches()
    return importlib.import_module(name)


@pytest.fixture
def user_module(tmp_path, monkeypatch):
    """A fresh module name on ``sys.path`` (forgotten afterwards) and its config dict."""
    name = f"byo_{uuid.uuid4().hex[:8]}"
    monkeypatch.syspath_prepend(str(tmp_path))
    monkeypatch.setattr(sys, "dont_write_bytecode", True)
    yield name, {
        "algo": "ddpg", "env": {"name": f"{name}:TorquePendulum"},
        "prior": {"kind": f"{name}:make_prior"},
        "sweep": {"seeds": 1, "lams": [0.0], "adaptive": False, "episodes": 2,
                  "chunk_episodes": 1, "eval_every": 0},
        "mixing": {"warmup_episodes": 1},
        "ddpg": {"hidden": [4, 4], "buffer_size": 64, "batch_size": 8}}
    sys.modules.pop(name, None)


def _record(data: dict) -> dict:
    """The checkpoint record a sweep of ``data`` writes (its env, learner and prior built)."""
    cfg = config_lib.validate(config_lib.from_dict(data))
    env = sweep_lib.make_env(cfg)
    agent = sweep_lib.make_agent(cfg, env)
    return sweep_lib.checkpoint_record(cfg, sweep_lib.make_plan(cfg, agent),
                                       (env, agent, sweep_lib.make_prior(cfg, env), None))


def test_a_changed_parameter_default_in_the_env_module_refuses_the_resume(
        tmp_path, user_module):
    name, data = user_module
    _module(tmp_path, name)
    record = _record(data)
    assert {name, "corerl_jax", "envs_jax"} <= set(record["code"])
    out = tmp_path / "out"
    checkpoint.save(out, 1, {"w": np.zeros((1, 3), np.float32)},
                    {"episode_return": np.zeros((1, 2), np.float32)}, record, keep=2)
    _module(tmp_path, name)  # the same code, imported again: resumes
    assert checkpoint.check_resumable(out, _record(data)) == [1]
    _module(tmp_path, name, mass="2.0")  # the true system is heavier; the config is the same
    changed = _record(data)
    assert changed["config"] == record["config"]
    with pytest.raises(checkpoint.ResumeError) as refused:
        checkpoint.check_resumable(out, changed)
    message = str(refused.value)
    assert f"the code of {name} changed" in message and "\n" not in message
    assert "--overwrite" in message and "--out" in message
    assert "corerl_jax" not in message.replace("--resume", "")


def test_a_changed_corerl_jax_or_a_record_without_code_is_refused(tmp_path):
    where = tmp_path / "checkpoints" / "3"
    now = {"corerl_jax": "b", "envs_jax": "e", "mine": "m"}
    checkpoint.check_same_code(dict(now), now, where)
    with pytest.raises(checkpoint.ResumeError, match=r"the code of corerl_jax, mine changed"):
        checkpoint.check_same_code({"corerl_jax": "a", "envs_jax": "e"}, now, where)
    with pytest.raises(checkpoint.ResumeError, match="records no code fingerprint"):
        checkpoint.check_same_code(None, now, where)
    checkpoint.check_same_code(None, None, where)  # a caller that built nothing


@pytest.mark.cli  # two short sweeps and one CLI process, about 30 s on 2 busy cores
def test_a_sweep_resumed_after_its_env_module_changed_is_refused_then_resumes(
        tmp_path, user_module):
    name, data = user_module
    _module(tmp_path, name)
    out = tmp_path / "out"
    with pytest.raises(sweep_lib.SweepInterruptedError):
        sweep_lib.run(config_lib.from_dict(data), progress=False, log=lambda *_: None,
                      out_dir=out, stop_requested=lambda: True, compile_cache=False)
    (tmp_path / "sweep.yaml").write_text(yaml.safe_dump(data))
    _module(tmp_path, name, mass="2.0")
    env = {"PYTHONPATH": f"{tmp_path}:{ROOT}", "PATH": "/usr/bin:/bin",
           "CORERL_JAX_NO_COMPILE_CACHE": "1", "JAX_PLATFORMS": "cpu"}
    res = subprocess.run([sys.executable, "-m", "corerl_jax.sweep", str(tmp_path / "sweep.yaml"),
                          "--out", str(out), "--resume", "--no-progress", "--no-figures"],
                         cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300,
                         check=False)
    assert res.returncode == 2, res.stderr
    errors = [line for line in res.stderr.splitlines() if line.startswith("error:")]
    assert len(errors) == 1 and f"the code of {name} changed" in errors[0], res.stderr
    _module(tmp_path, name)  # the code the checkpoint was made with: it resumes
    done = sweep_lib.run(config_lib.from_dict(data), progress=False, log=lambda *_: None,
                         out_dir=out, resume=True, compile_cache=False)
    assert done.metrics["episode_return"].shape == (1, 1, 2)
    assert np.isfinite(done.metrics["prior_return"]).all()
