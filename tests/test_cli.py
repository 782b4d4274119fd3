"""The one launcher: ``corerl-sweep`` and ``python -m corerl_jax.sweep`` are the same run."""

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import corerl_jax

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
    metas = [json.loads((o / "meta.json").read_text()) for o in outs.values()]
    devices = [m["device"] for m in metas]
    assert [m["corerl_jax_version"] for m in metas] == [corerl_jax.__version__] * 2
    assert devices[0] == devices[1] and devices[0]["used"] == min(2, os.cpu_count())
    assert ((outs["module"] / "results.csv").read_bytes()
            == (outs["script"] / "results.csv").read_bytes())


def test_resume_command_repeats_the_flags_of_the_run():
    from corerl_jax.cli import resume_command

    argv = ["my cfg.yaml", "--out", "runs/x", "--seeds", "3", "--overwrite", "--import", "m"]
    assert resume_command(argv) == ("python -m corerl_jax.sweep 'my cfg.yaml' --out runs/x"
                                    " --seeds 3 --import m --resume")
    assert resume_command(["c.yaml", "--resume"]).endswith("c.yaml --resume")


def test_import_flag_registers_a_name_and_bad_input_leaves_no_empty_out(tmp_path, capsys,
                                                                        monkeypatch):
    import envs_jax
    from corerl_jax import cli

    monkeypatch.setattr(envs_jax, "_REGISTRY", dict(envs_jax._REGISTRY))
    monkeypatch.delitem(sys.modules, "tests.byo_register", raising=False)
    monkeypatch.syspath_prepend(str(ROOT))
    cfg = tmp_path / "c.yaml"
    cfg.write_text("algo: ddpg\nenv: {name: byo_registered_pendulum}\nprior: {kind: pd}\n")
    out = tmp_path / "out"
    # without the import the name is unknown (and the --out it made is removed again)
    assert cli.main([str(cfg), "--out", str(out), "--no-progress"]) == 2
    assert "unknown env 'byo_registered_pendulum'" in capsys.readouterr().err
    assert not out.exists()
    assert cli.main([str(cfg), "--import", "tests.no_such_mod", "--out", str(out)]) == 2
    assert capsys.readouterr().err.startswith("error: --import tests.no_such_mod: cannot import")
    # with it the name resolves: a bad prior option is the next error
    cfg.write_text("algo: ddpg\nenv: {name: byo_registered_pendulum}\n"
                   "prior: {kind: pd, options: {kq: 1}}\n")
    assert cli.main([str(cfg), "--import", "tests.byo_register", "--out", str(out),
                     "--no-progress"]) == 2
    assert "prior.options: unknown option(s) ['kq']" in capsys.readouterr().err
    assert not out.exists()
    kept = tmp_path / "kept"
    kept.mkdir()
    assert cli.main([str(cfg), "--import", "tests.byo_register", "--out", str(kept),
                     "--no-progress"]) == 2
    assert kept.is_dir()  # a folder that was there before stays


def test_help_shows_the_default_out(capsys):
    from corerl_jax import cli

    with pytest.raises(SystemExit):
        cli.build_parser().parse_args(["--help"])
    assert "(default: runs/sweep)" in " ".join(capsys.readouterr().out.split())
