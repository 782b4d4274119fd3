"""The sweep: one compiled program per grid, sharding, outputs, and errors before work."""

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

from corerl_jax import config as config_lib
from corerl_jax import results
from corerl_jax import sweep as sweep_lib

TINY = "tests/configs/tiny.yaml"
ROOT = Path(__file__).resolve().parents[1]


def _cli(*args, env_extra=None, cwd=ROOT):
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    env.update(env_extra or {})
    return subprocess.run([sys.executable, "-m", "corerl_jax.sweep", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=600, check=False)


def _grid(seeds, lams):
    cfg = config_lib.load(TINY)
    s = dataclasses.replace(cfg.sweep, seeds=seeds, lams=tuple(lams), adaptive=True, episodes=2,
                            chunk_episodes=1)
    return config_lib.validate(dataclasses.replace(cfg, sweep=s))


def _count_compiles(cfg):
    """(all backend compiles, compiles of the chunk program, output) of one sweep."""
    count = []

    def listener(event, duration, **kwargs):
        if event == "/jax/core/compile/backend_compile_duration":
            count.append(duration)

    traced = []
    original = sweep_lib.DDPG.run_chunk

    def counting_run_chunk(self, *args):
        traced.append(1)
        return original(self, *args)

    jax.monitoring.register_event_duration_secs_listener(listener)
    sweep_lib.DDPG.run_chunk = counting_run_chunk
    try:
        out = sweep_lib.run(cfg, progress=False, log=lambda *_: None)
    finally:
        sweep_lib.DDPG.run_chunk = original
        jax.monitoring.unregister_event_duration_listener(listener)
    return len(count), len(traced), out


def test_one_compilation_whatever_the_grid_size():
    cfg_small, cfg_large = _grid(2, [0]), _grid(4, [0, 1])  # 2 x 2 and 3 variants x 4 seeds
    # warm-up: the prior synthesis (host-side, op by op) compiles once per process
    cfg = _grid(1, [])
    env = sweep_lib.make_env(cfg)
    sweep_lib.make_plan(cfg, sweep_lib.make_agent(cfg, env))
    sweep_lib.make_prior(cfg, env)
    n_small, chunk_small, out_small = _count_compiles(cfg_small)
    n_large, chunk_large, out_large = _count_compiles(cfg_large)
    # init and the chunk program compile once per grid (the chunk is reused by both
    # chunks), and nothing else compiles: lambda is a traced value, not a constant
    assert chunk_small == chunk_large == 1
    assert n_small == n_large == 2, (n_small, n_large)
    assert out_small.metrics["improvement"].shape == (2, 2, 2)
    assert out_large.metrics["improvement"].shape == (3, 4, 2)
    # same seed index, same lambda: identical runs whatever else is in the grid
    np.testing.assert_allclose(out_small.metrics["prior_return"][0, :2],
                               out_large.metrics["prior_return"][0, :2], rtol=1e-6)


def test_cli_outputs_and_sharding_over_two_host_devices(tmp_path):
    one, two = tmp_path / "one", tmp_path / "two"
    r1 = _cli(TINY, "--out", str(one), "--no-progress", "--host-devices", "1")
    # default: one device per core (forced to 2 here, whatever this machine has)
    r2 = _cli(TINY, "--out", str(two), "--no-progress", "--no-figures",
              env_extra={"XLA_FLAGS": "--xla_force_host_platform_device_count=2"})
    assert r1.returncode == 0 and r2.returncode == 0, r1.stderr + r2.stderr
    assert "grid: 3 variants x 2 seeds = 6 runs" in r1.stdout and "memory estimate" in r1.stdout
    assert "on 2 cpu device(s)" in r2.stdout and "on 1 cpu device(s)" in r1.stdout
    assert json.loads((two / "meta.json").read_text())["device"]["used"] == 2

    cols = results.read_csv(one / "results.csv")
    cfg = config_lib.load(TINY)
    assert len(cols["episode"]) == 3 * cfg.sweep.seeds * cfg.sweep.episodes
    for name in ("max_abs_theta", "max_abs_x", "max_state_norm", "critic_loss"):
        assert name in cols
    np.testing.assert_allclose(cols["improvement"], cols["episode_return"] - cols["prior_return"],
                               rtol=1e-5, atol=1e-3)
    adaptive = cols["lam_mode"] == "adaptive"
    assert np.all(np.isnan(cols["lam"][adaptive])) and np.all(cols["lam_max"][adaptive] == 15)
    np.testing.assert_allclose(cols["lam_mean"][cols["variant"] == "lam=4"], 4.0, rtol=1e-6)
    # eval every 2 episodes: episodes 1, 3 have a value, 0, 2 are empty
    ev = cols["eval_return"].reshape(3, 2, 4)
    assert np.all(np.isnan(ev[:, :, 0::2])) and np.all(np.isfinite(ev[:, :, 1::2]))
    assert np.all(cols["max_abs_theta"] >= 0)
    meta = json.loads((one / "meta.json").read_text())
    for key in ("versions", "device", "compile_seconds", "run_seconds", "env_steps_per_second"):
        assert key in meta
    assert meta["versions"]["jax"] == jax.__version__
    assert json.loads((one / "config.json").read_text())["sweep"]["seeds"] == 2
    for fig in ("improvement.png", "lambda_tradeoff.png"):
        assert (one / fig).stat().st_size > 10_000

    # the grid split over two devices gives the same runs
    other = results.read_csv(two / "results.csv")
    for name in ("episode_return", "prior_return", "lam_mean", "max_abs_theta"):
        np.testing.assert_allclose(cols[name], other[name], rtol=2e-3, atol=1e-3, err_msg=name)


def test_default_splits_the_cpu_into_one_device_per_core():
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    code = ("import sys; from corerl_jax.hostdevices import configure_host_devices as c;"
            "c(sys.argv[1:]); import jax; print(len(jax.devices()))")
    for argv, expected in [([], len(os.sched_getaffinity(0))), (["--host-devices", "3"], 3)]:
        res = subprocess.run([sys.executable, "-c", code, *argv], env=env, capture_output=True,
                             text=True, check=True, cwd=ROOT)
        assert int(res.stdout.strip().splitlines()[-1]) == expected


def test_bad_config_fails_fast_and_keeps_existing_outputs(tmp_path, capsys):
    (tmp_path / "results.csv").write_text("precious\n")
    bad = tmp_path / "bad.yaml"
    bad.write_text(Path(TINY).read_text() + "\nextra_key: 1\n")
    assert sweep_lib.main([str(bad), "--out", str(tmp_path), "--no-progress"]) == 2
    assert "unknown key(s) ['extra_key'] in top level" in capsys.readouterr().err
    assert (tmp_path / "results.csv").read_text() == "precious\n"
    assert sweep_lib.main([TINY, "--lams", "0,-2", "--out", str(tmp_path)]) == 2
    assert "sweep.lams[1]" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        sweep_lib.main([TINY, "--lams", "0,x"])
    assert "--lams: expected comma-separated numbers" in capsys.readouterr().err


def test_memory_estimate_refuses_before_compiling(tmp_path, capsys):
    big = tmp_path / "big.yaml"
    big.write_text(Path(TINY).read_text().replace("buffer_size: 1000", "buffer_size: 2000000000"))
    assert sweep_lib.main([str(big), "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    captured = capsys.readouterr()
    assert "lower ddpg.buffer_size" in captured.err and "compiled" not in captured.out
    assert "memory estimate" in captured.out
    assert not (tmp_path / "o").exists()


@pytest.mark.parametrize("flag", ["--seeds", "--episodes", "--chunk-episodes"])
def test_cli_integer_flags_validate(flag, tmp_path, capsys):
    assert sweep_lib.main([TINY, flag, "0", "--out", str(tmp_path)]) == 2
    assert "expected a value > 0" in capsys.readouterr().err
