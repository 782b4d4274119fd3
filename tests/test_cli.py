"""The one launcher: ``corerl-sweep`` and ``python -m corerl_jax.sweep`` are the same run."""

import errno
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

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


QUIET = ("--no-progress", "--no-figures")


@pytest.fixture(scope="module")
def tiny_reference(tmp_path_factory):
    """results.csv of the tiny sweep run through, uninterrupted (in this process)."""
    from corerl_jax import cli

    out = tmp_path_factory.mktemp("reference")
    assert cli.main([TINY, "--out", str(out), *QUIET]) == 0
    return (out / "results.csv").read_bytes()


def _full_disk(monkeypatch, name: str, after: int) -> dict:
    """Writes of ``name`` fail (ENOSPC, naming no file, as a write(2) does) from the
    ``after``-th on, while ``state["full"]``."""
    from corerl_jax.runtime import atomic

    original, state = atomic.atomic_write, {"calls": 0, "full": True}

    def atomic_write(path, write, **kw):
        if Path(path).name == name:
            state["calls"] += 1
            if state["full"] and state["calls"] >= after:
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        return original(path, write, **kw)

    monkeypatch.setattr(atomic, "atomic_write", atomic_write)
    return state


@pytest.mark.parametrize(("name", "after", "saved", "extra"), [
    ("results.csv", 1, 2, ()),  # the first rewrite, after chunk 1 (then rate-limited)
    ("progress.json", 2, 3, ()),  # written after every chunk: the second, after chunk 2
    ("trackers.json", 2, 2, ("--log", "tensorboard")),  # written at the start, then per chunk
])
def test_a_write_error_of_a_live_output_is_exit_4_in_one_line_and_resume_loses_nothing(
        tmp_path, capsys, monkeypatch, tiny_reference, name, after, saved, extra):
    from corerl_jax import cli
    from corerl_jax.runtime import checkpoint

    if extra:
        pytest.importorskip("tensorboardX")
    out = tmp_path / "out"
    disk = _full_disk(monkeypatch, name, after)
    capsys.readouterr()
    assert cli.main([TINY, "--out", str(out), *QUIET, *extra]) == cli.DISK_ERROR
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err  # no traceback
    assert str(out / name) in err and "No space left on device" in err
    # the stop after the chunk already queued, with a checkpoint (the defaults: by time)
    assert f"the checkpoint after chunk {saved} is saved" in err
    assert checkpoint.latest_step(out) == saved and not (out / "meta.json").exists()
    disk["full"] = False  # space freed
    assert cli.main([TINY, "--out", str(out), *QUIET, *extra, "--resume"]) == 0
    assert (out / "results.csv").read_bytes() == tiny_reference


def test_an_interrupted_overwrite_leaves_no_file_of_the_old_study(tmp_path, capsys,
                                                                 monkeypatch):
    import signal

    import corerl_jax
    from corerl_jax import cli
    from corerl_jax.outputs import results
    from corerl_jax.sweep import live, outdir

    pytest.importorskip("tensorboardX")
    out = tmp_path / "out"
    assert cli.main([TINY, "--out", str(out), "--no-progress", "--episodes", "2",
                     "--log", "tensorboard"]) == 0  # with its figures and a tracker
    before = sorted(p.name for p in out.iterdir())
    assert {"summary.csv", "improvement.png", "tensorboard", "trackers.json"} <= set(before)
    shutil.copytree(out, tmp_path / "old")
    bad = tmp_path / "bad.yaml"
    bad.write_text(Path(TINY).read_text() + "\nextra_key: 1\n")
    assert cli.main([str(bad), "--out", str(out), "--overwrite", "--no-progress"]) == 2
    assert sorted(p.name for p in out.iterdir()) == before  # a bad config loses nothing
    # --overwrite without --log, stopped by SIGTERM as its second chunk runs
    chunk_done = live.LiveOutputs.chunk_done

    def terminated(self, c, gathered):
        chunk_done(self, c, gathered)
        if c == 0:
            os.kill(os.getpid(), signal.SIGTERM)

    monkeypatch.setattr(live.LiveOutputs, "chunk_done", terminated)
    capsys.readouterr()
    assert cli.main([TINY, "--out", str(out), *QUIET, "--overwrite", "--episodes", "4"]) == (
        128 + signal.SIGTERM)
    assert "interrupted after chunk 2 of 4" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == ["checkpoints", "progress.json",
                                                     "results.csv"]
    assert corerl_jax.load(out).summary is None  # not the old study's
    assert set(results.read_csv(out)["episode"]) == {0, 1}
    # the one list of what a study owns names everything the old study wrote
    assert [p.name for p in outdir.study_entries(tmp_path / "old")] != []
    assert sorted(p.name for p in outdir.study_entries(tmp_path / "old")) == before


@pytest.mark.parametrize("saved", [True, False])
def test_a_stop_voted_by_another_process_exits_with_its_signal_and_the_hint(
        tmp_path, capsys, monkeypatch, saved):
    import signal

    from corerl_jax import cli
    from corerl_jax import sweep as sweep_lib

    def stopped_by_the_other_process(cfg, **kw):  # this process got no signal itself
        raise sweep_lib.SweepInterruptedError("interrupted after chunk 2 of 6",
                                              signal=signal.SIGTERM, saved=saved)

    monkeypatch.setattr(sweep_lib, "run", stopped_by_the_other_process)
    argv = [TINY, "--out", str(tmp_path / "o"), "--no-progress", "--seeds", "3"]
    assert cli.main(argv) == 128 + signal.SIGTERM
    err = capsys.readouterr().err
    assert ("Resume with:" in err) == saved
    if saved:
        assert cli.resume_command(argv) in err


@pytest.mark.parametrize("argv, expected", [([], "1"), (["--host-devices", "3"], "3")])
def test_a_configs_own_host_devices_is_applied_unless_the_flag_says_otherwise(
        tmp_path, argv, expected):
    # the YAML's sweep.host_devices was once validated and then never applied
    cfg = yaml.safe_load((ROOT / TINY).read_text())
    cfg["sweep"]["host_devices"] = 1
    path = tmp_path / "one_device.yaml"
    path.write_text(yaml.safe_dump(cfg))
    code = ("import sys; from corerl_jax.cli import prepare_process;"
            " prepare_process(sys.argv[1:]); import jax; print(len(jax.devices()))")
    res = subprocess.run([sys.executable, "-c", code, str(path), "--out", str(tmp_path), *argv],
                         cwd=ROOT, env=_clean_env(), capture_output=True, text=True,
                         timeout=120, check=True)
    assert res.stdout.split()[-1] == expected


def test_the_api_applies_a_configs_own_host_devices(tmp_path):
    code = ("import sys; from corerl_jax import api; api._host_devices(None,"
            " {'sweep': {'host_devices': 3}}); import jax; print(len(jax.devices()))")
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=_clean_env(),
                         capture_output=True, text=True, timeout=120, check=True)
    assert res.stdout.split()[-1] == "3"
