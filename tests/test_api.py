"""``corerl_jax.run``: the CLI's overrides as keywords, errors in the API's spelling, one
reused default folder, no empty folder after a bad input.

The default tests stop before anything compiles; the whole sweep carries the ``cli``
marker (``python -m pytest -q -m cli tests/test_api.py``).
"""

from __future__ import annotations

import inspect
import warnings
from pathlib import Path

import jax
import pytest

import corerl_jax
from corerl_jax import api, cli
from corerl_jax import config as config_lib
from corerl_jax.config import ConfigError
from corerl_jax.runtime import checkpoint

ROOT = Path(__file__).resolve().parents[1]
TINY = ROOT / "tests/configs/tiny.yaml"
# run()'s own spelling of the CLI's other flags: dest -> keyword
RUN_OPTIONS = {"out": "out", "resume": "resume", "overwrite": "overwrite",
               "no_figures": "figures", "no_progress": "progress",
               "no_compile_cache": "compile_cache"}
# what only a command line does: importing a module (a script imports it itself) and
# starting several processes (jax.distributed, docs/scale.md)
CLI_ONLY = {"config", "help", "imports", "distributed", "coordinator", "num_processes",
            "process_id", "list_configs", "show_config", "version"}
# one value per override and the sweep field it must set
VALUES = {"seeds": (3, 3), "lams": ([0, 8], (0.0, 8.0)), "adaptive": (False, False),
          "rules": ("paper,scaled", ("paper", "scaled")),
          "grid": ({"ddpg.actor_lr": [1e-4, 1e-3]}, None), "log": ("tensorboard", ("tensorboard",)),
          "episodes": (5, 5), "seed": (7, 7), "chunk_episodes": (3, 3),
          "checkpoint_every": (2, 2), "checkpoint_minutes": (1.5, 1.5), "host_devices": (2, 2)}


def test_every_cli_override_flag_is_a_run_keyword_and_sets_its_field():
    dests = {a.dest for a in cli.build_parser()._actions}
    unclassified = dests - set(cli.OVERRIDES) - set(RUN_OPTIONS) - CLI_ONLY
    assert not unclassified, f"a CLI flag that run() does not take: {sorted(unclassified)}"
    assert set(cli.OVERRIDES) <= dests  # and no override without its flag
    params = inspect.signature(corerl_jax.run).parameters
    for name in (*cli.OVERRIDES, *RUN_OPTIONS.values()):
        assert params[name].kind is inspect.Parameter.KEYWORD_ONLY, name
    assert set(VALUES) == set(cli.OVERRIDES)
    base = config_lib.load(TINY)
    for name, (value, want) in VALUES.items():
        cfg = cli.apply_overrides(base, api._namespace({name: value}))
        got = getattr(cfg.sweep, cli.OVERRIDES[name])
        if name == "grid":
            assert tuple(got["ddpg.actor_lr"]) == (1e-4, 1e-3)
        else:
            assert got == want, name
    cfg = cli.apply_overrides(base, api._namespace({"log": ["tensorboard", "mlflow"]}))
    assert cfg.sweep.log == ("tensorboard", "mlflow")  # a list, as "tensorboard,mlflow"


def test_a_callable_log_still_prints_with_a_deprecation_warning():
    lines = []
    overrides = {"log": lines.append, "seeds": 2}
    with pytest.warns(DeprecationWarning, match="print_fn="):
        assert api._print_fn(print, overrides) == lines.append
    assert overrides == {"seeds": 2}  # not a tracker override any more
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert api._print_fn(lines.append, {"log": "tensorboard"}) == lines.append


def test_log_tensorboard_is_the_trackers_and_a_bad_input_leaves_no_folder(tmp_path, capsys):
    # it was both the message callback and the trackers: TypeError, and an empty folder
    out = tmp_path / "new" / "out"
    with pytest.raises(checkpoint.ResumeError) as e:
        corerl_jax.run(TINY, out=out, log="tensorboard", resume=True)
    assert str(e.value).startswith("resume=True: no") and "--" not in str(e.value)
    assert "setup: the cartpole env" in capsys.readouterr().out  # print_fn: print
    assert not (tmp_path / "new").exists()  # neither folder this call made is left
    lines = []
    with pytest.raises(checkpoint.ResumeError):
        corerl_jax.run(TINY, out=out, resume=True, print_fn=lines.append)
    assert any(line.startswith("setup: the cartpole env") for line in lines)


def test_errors_name_the_keyword_not_the_cli_flag(tmp_path):
    (tmp_path / "results.csv").write_text("")
    with pytest.raises(ConfigError) as e:
        corerl_jax.run(TINY, out=tmp_path)
    message = str(e.value)
    assert message.startswith(f"out: {tmp_path} already holds results.csv")
    assert "pass resume=True to continue that sweep or overwrite=True" in message
    assert "--" not in message
    assert (api.respell("choose another --out or --no-figures; --seeds: x --log_dir")
            == "choose another out= or figures=False; seeds: x --log_dir")
    # the CLI keeps its flags
    assert cli.main([str(TINY), "--out", str(tmp_path), "--no-progress"]) == 2


def test_without_out_one_folder_per_config_is_reused(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert api.default_out(TINY, None) == Path("runs/tiny")
    cfg = config_lib.load(TINY)
    assert api.default_out({"env": {"name": "cartpole"}}, cfg) == Path("runs/cartpole_ddpg")
    byo = config_lib.from_dict({"env": {"name": "tests.byo_system:TorquePendulum"},
                                "prior": {"kind": "tests.byo_system:make_prior"}})
    assert api.default_out({}, byo) == Path("runs/TorquePendulum_ddpg")
    with pytest.raises(checkpoint.ResumeError):  # a bad input: no runs/ left behind
        corerl_jax.run(TINY, resume=True, print_fn=lambda *_: None)
    assert not (tmp_path / "runs").exists()
    (tmp_path / "runs/tiny").mkdir(parents=True)
    (tmp_path / "runs/tiny/results.csv").write_text("")  # an earlier call's sweep
    with pytest.raises(ConfigError, match=r"out: runs/tiny already holds results\.csv; pass"
                                          r" resume=True"):
        corerl_jax.run(TINY, print_fn=lambda *_: None)


def test_host_devices_that_this_process_cannot_have_is_one_line(tmp_path):
    n = jax.local_device_count()
    with pytest.raises(ConfigError, match=rf"host_devices={n + 3}: this process already has"
                                          rf" {n} CPU device"):
        corerl_jax.run(TINY, out=tmp_path / "x", host_devices=n + 3)
    assert not (tmp_path / "x").exists()


@pytest.mark.cli
def test_a_sweep_with_trackers_and_checkpoints_by_keyword(tmp_path):
    res = corerl_jax.run(TINY, out=tmp_path / "a", episodes=2, log="tensorboard",
                         checkpoint_every=1, figures=False, progress=False,
                         print_fn=lambda *_: None)
    assert res.finished and len(res.results) == 3 * 2 * 2
    assert any((tmp_path / "a" / "tensorboard").rglob("events.out.tfevents.*"))
    assert checkpoint.latest_step(tmp_path / "a") == 2  # one per chunk, the last kept
