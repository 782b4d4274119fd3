"""The persistent compilation cache: where it lives, how it is turned off, and that a
second run of the same sweep loads its programs (same results, far less compiling).

The cold-then-warm runs are whole CLI processes (about 1.5 minutes on 2 cores), so they
carry the ``cli`` marker: ``python -m pytest -q -m cli tests/test_compile_cache.py``."""

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from corerl_jax.runtime import compile_cache

ROOT = Path(__file__).resolve().parents[1]


def test_cache_folder_follows_xdg_and_the_override(monkeypatch, tmp_path):
    monkeypatch.delenv(compile_cache.ENV_DIR, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    host = compile_cache.host_tag()  # programs compiled for one CPU stay with that CPU
    assert host == compile_cache.host_tag() and len(host.split("-")[-1]) == 12
    assert compile_cache.default_cache_dir() == tmp_path / "xdg" / "corerl_jax" / "xla" / host
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    home = tmp_path / "home" / ".cache" / "corerl_jax" / "xla" / host
    assert compile_cache.default_cache_dir() == home
    monkeypatch.setenv(compile_cache.ENV_DIR, str(tmp_path / "mine"))
    assert compile_cache.default_cache_dir() == tmp_path / "mine"
    for off in ("1", "true", "YES"):
        monkeypatch.setenv(compile_cache.ENV_OFF, off)
        assert compile_cache.disabled_by_env() and compile_cache.enable() is None
    monkeypatch.setenv(compile_cache.ENV_OFF, "0")
    assert not compile_cache.disabled_by_env()


def _env(cache):
    """This process's environment with the caches in ``cache`` and no XLA flags."""
    env = {k: v for k, v in os.environ.items()
           if k not in ("XLA_FLAGS", "JAX_COMPILATION_CACHE_DIR", compile_cache.ENV_OFF)}
    env[compile_cache.ENV_DIR] = str(cache)
    env["XDG_CONFIG_HOME"] = str(Path(cache).parent / "config")  # the program cache's secret
    return env


def _sweep(out, cache, *flags, config="tests/configs/tiny.yaml"):
    res = subprocess.run([sys.executable, "-m", "corerl_jax.sweep", config,
                          "--out", str(out), "--no-progress", "--no-figures", *flags],
                         cwd=ROOT, env=_env(cache), capture_output=True, text=True, timeout=600,
                         check=False)
    assert res.returncode == 0, res.stderr
    return json.loads((out / "meta.json").read_text()), (out / "results.csv").read_text()


@pytest.mark.cli
def test_second_run_loads_the_cached_program_with_identical_results(tmp_path):
    cache = tmp_path / "cache"
    cold, rows_cold = _sweep(tmp_path / "a", cache)
    entries = sorted(p.name for p in cache.iterdir())
    programs = sorted(p.name for p in (cache / "programs").iterdir())
    assert cold["compile_cache"] and entries and len(programs) == 1  # the chunk program
    warm, rows_warm = _sweep(tmp_path / "b", cache)
    assert rows_warm == rows_cold
    # every program of the second run was found in the cache: nothing new was written,
    # and the traced programs were loaded too (no Python tracing)
    assert sorted(p.name for p in cache.iterdir()) == entries
    assert sorted(p.name for p in (cache / "programs").iterdir()) == programs
    assert (cold["programs"], warm["programs"]) == ("traced", "loaded")
    # and the cached path computes what the plain one does, to the byte
    _, rows_plain = _sweep(tmp_path / "c", tmp_path / "unused", "--no-compile-cache")
    assert rows_plain == rows_cold


@pytest.mark.cli
@pytest.mark.parametrize("learner", ["ppo", "trpo"])
def test_on_policy_learners_load_their_cached_program(tmp_path, learner):
    # a loaded init program of these learners crashed XLA:CPU (a segfault): this catches
    # a crash of whatever is loaded, as a non-zero exit of the second run
    config = f"tests/configs/tiny_{learner}.yaml"
    cold, rows_cold = _sweep(tmp_path / "a", tmp_path / "cache", config=config)
    warm, rows_warm = _sweep(tmp_path / "b", tmp_path / "cache", config=config)
    assert rows_warm == rows_cold and (cold["programs"], warm["programs"]) == ("traced",
                                                                             "loaded")


@pytest.mark.cli
def test_compile_only_fills_the_cache_the_next_sweep_loads(tmp_path):
    # what benchmarks/speed/compile_times.py times: the set-up and compile of run(), nothing run
    cache = tmp_path / "cache"
    code = ("import dataclasses, json; from corerl_jax import config, sweep;"
            " sweep.prepare_process([]);"  # the host devices of the CLI (one per core)
            " print(json.dumps(dataclasses.asdict(sweep.compile_only("
            "config.load('tests/configs/tiny.yaml'), log=lambda *_: None))))")
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=_env(cache),
                         capture_output=True, text=True, timeout=600, check=False)
    assert res.returncode == 0, res.stderr
    cost = json.loads(res.stdout.strip().splitlines()[-1])
    assert cost["programs"] == "traced" and cost["compile_seconds"] > 0
    assert cost["setup_seconds"] > 0 and len(list((cache / "programs").iterdir())) == 1
    warm, _ = _sweep(tmp_path / "b", cache)
    assert warm["programs"] == "loaded"


def test_no_compile_cache_flag_reaches_run(monkeypatch):
    from corerl_jax import sweep

    assert sweep.build_parser().parse_args(["x.yaml", "--no-compile-cache"]).no_compile_cache
    seen = {}

    def fake_run(cfg, **kw):
        seen.update(kw)
        raise sweep.ConfigError("stop here")

    monkeypatch.setattr(sweep, "run", fake_run)
    assert sweep.main(["tests/configs/tiny.yaml", "--no-compile-cache", "--out",
                       str(ROOT / "runs" / "never-written")]) == 2
    assert seen["compile_cache"] is False
