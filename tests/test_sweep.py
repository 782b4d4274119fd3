"""The sweep: one compiled program per grid, sharding, outputs, and errors before work.

The runs of the command line in subprocesses (outputs and two devices; kill, interrupt and
resume) carry the ``cli`` marker: ``python -m pytest -q -m cli tests/test_sweep.py``."""

import dataclasses
import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import jax
import numpy as np
import pytest

from corerl_jax import config as config_lib
from corerl_jax import grid as grid_lib
from corerl_jax import sweep as sweep_lib
from corerl_jax.learners.ddpg import DDPG
from corerl_jax.outputs import results, stats
from corerl_jax.runtime import checkpoint as sweep_checkpoint
from tests.caches import counted_compiles

TINY = "tests/configs/tiny.yaml"
ROOT = Path(__file__).resolve().parents[1]


def _env(extra=None):
    # the CLI subprocesses inherit the session's persistent XLA cache (tests/conftest.py),
    # shared by every worker and keyed by the program, so it cannot change any result
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    env.update(extra or {})
    return env


def _cli(*args, env_extra=None, cwd=ROOT):
    env = _env(env_extra)
    return subprocess.run([sys.executable, "-m", "corerl_jax.sweep", *args], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=600, check=False)


def _grid(seeds, lams):
    cfg = config_lib.load(TINY)
    s = dataclasses.replace(cfg.sweep, seeds=seeds, lams=tuple(lams), adaptive=True, episodes=2,
                            chunk_episodes=1)
    return config_lib.validate(dataclasses.replace(cfg, sweep=s))


def _count_compiles(cfg, learner=DDPG):
    """(all backend compiles, compiles of the chunk program, output) of one sweep."""
    traced = []
    original = learner.run_chunk

    def counting_run_chunk(self, *args):
        traced.append(1)
        return original(self, *args)

    learner.run_chunk = counting_run_chunk
    try:
        # (no program cache: a program another test stored would be loaded, not traced)
        with counted_compiles() as count:
            out = sweep_lib.run(cfg, progress=False, log=lambda *_: None, compile_cache=False)
    finally:
        learner.run_chunk = original
    return len(count), len(traced), out


@pytest.fixture(scope="module")
def small_grid():
    """The 2 x 2 grid (lam=0, adaptive; 2 seeds, 2 episodes), its compiles counted."""
    # warm-up: the prior synthesis (host-side, op by op) compiles once per process
    cfg = _grid(1, [])
    env = sweep_lib.make_env(cfg)
    sweep_lib.make_plan(cfg, sweep_lib.make_agent(cfg, env))
    sweep_lib.make_prior(cfg, env)
    return _count_compiles(_grid(2, [0]))


def test_one_compilation_whatever_the_grid_size(small_grid):
    n_small, chunk_small, out_small = small_grid
    n_large, chunk_large, out_large = _count_compiles(_grid(4, [0, 1]))  # 3 variants x 4 seeds
    # init and the chunk program compile once per grid (the chunk is reused by both
    # chunks), and nothing else compiles: lambda is a traced value, not a constant
    assert chunk_small == chunk_large == 1
    assert n_small == n_large == 2, (n_small, n_large)
    assert out_small.metrics["improvement"].shape == (2, 2, 2)
    assert out_large.metrics["improvement"].shape == (3, 4, 2)
    # same seed index, same lambda: identical runs whatever else is in the grid
    np.testing.assert_allclose(out_small.metrics["prior_return"][0, :2],
                               out_large.metrics["prior_return"][0, :2], rtol=1e-6)


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """An uninterrupted tiny sweep on one device: (output dir, completed process)."""
    out = tmp_path_factory.mktemp("reference") / "out"
    return out, _cli(TINY, "--out", str(out), "--no-progress", "--host-devices", "1")


@pytest.mark.cli
def test_cli_outputs_and_sharding_over_two_host_devices(reference, tmp_path):
    one, r1 = reference
    two = tmp_path / "two"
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
    # eval every 2 episodes: episodes 1, 3, 5 have a value, 0, 2, 4 are empty
    ev = cols["eval_return"].reshape(3, 2, 6)
    assert np.all(np.isnan(ev[:, :, 0::2])) and np.all(np.isfinite(ev[:, :, 1::2]))
    assert np.all(cols["max_abs_theta"] >= 0)
    meta = json.loads((one / "meta.json").read_text())
    for key in ("versions", "device", "compile_seconds", "run_seconds", "env_steps_per_second"):
        assert key in meta
    assert 0 < meta["setup_seconds"] < 60  # env, prior, learner, plan: before any compile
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
    code = ("import sys; from corerl_jax.runtime.hostdevices import configure_host_devices as c;"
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
    env_typo = tmp_path / "env.yaml"
    env_typo.write_text(Path(TINY).read_text().replace("name: cartpole", "name: cartpol"))
    assert sweep_lib.main([str(env_typo), "--out", str(tmp_path / "e")]) == 2
    err = capsys.readouterr().err
    assert "env: unknown env 'cartpol'; expected one of ['car_following', 'cartpole'," in err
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
    assert not (tmp_path / "o").exists()  # nothing written: the folder it made is gone


@pytest.mark.parametrize("flag", ["--seeds", "--episodes", "--chunk-episodes"])
def test_cli_integer_flags_validate(flag, tmp_path, capsys):
    assert sweep_lib.main([TINY, flag, "0", "--out", str(tmp_path)]) == 2
    assert "expected a value > 0" in capsys.readouterr().err


def _wait_for_checkpoint(out, step, proc, timeout=300):
    deadline = time.monotonic() + timeout
    while not (out / "checkpoints" / str(step)).is_dir():
        if proc.poll() is not None:
            pytest.fail(f"the sweep ended (rc {proc.returncode}) before checkpoint {step}")
        if time.monotonic() > deadline:
            pytest.fail(f"no checkpoint {step} after {timeout} s")
        time.sleep(0.01)


def _popen(*args, log: Path):
    """A sweep in the background, its output to ``log`` (a pipe nobody reads could block)."""
    with log.open("w") as f:
        return subprocess.Popen([sys.executable, "-m", "corerl_jax.sweep", *args], cwd=ROOT,
                                env=_env(), stdout=f, stderr=subprocess.STDOUT, text=True)


@pytest.mark.cli
def test_sigkill_at_a_random_moment_then_sigterm_then_resume_is_identical(tmp_path, capsys):
    # 40 one-episode chunks: long enough that neither stop can come after the end (with the
    # tiny config's 6 the sweep sometimes finished first and the test skipped its checks)
    longer = ("--no-progress", "--host-devices", "1", "--episodes", "40")
    ref_dir = tmp_path / "reference"
    ref = _cli(TINY, "--out", str(ref_dir), "--no-figures", *longer)
    assert ref.returncode == 0, ref.stderr
    out = tmp_path / "out"
    args = (TINY, "--out", str(out), *longer, "--checkpoint-every", "1")
    rng = random.Random()  # a random moment: results must not depend on it
    # 1. SIGKILL at a random moment after the first checkpoint
    proc = _popen(*args, log=tmp_path / "kill.log")
    _wait_for_checkpoint(out, 1, proc)
    time.sleep(rng.uniform(0.0, 0.3))
    proc.kill()
    proc.wait(timeout=60)
    assert proc.returncode == -signal.SIGKILL, "the sweep finished before the kill"
    assert not (out / "meta.json").exists()  # unfinished (results.csv: the chunks so far)
    # 2. resume, and stop it with SIGTERM (a cluster's preemption): it finishes the chunk,
    # checkpoints and says how to resume, leaving no temporary folder
    step = sweep_checkpoint.latest_step(out)
    proc = _popen(*args, "--resume", log=tmp_path / "sigterm.log")
    _wait_for_checkpoint(out, step + 1, proc)
    proc.send_signal(signal.SIGTERM)
    proc.wait(timeout=300)
    err = (tmp_path / "sigterm.log").read_text()
    assert proc.returncode == 128 + signal.SIGTERM, err
    assert "interrupted after chunk" in err and "--resume" in err
    # the whole command, the run's own flags included
    from corerl_jax.cli import resume_command

    assert resume_command([*args, "--resume"]) in err
    assert sweep_checkpoint.latest_step(out) > step + 1  # the stop's own checkpoint
    assert [p.name for p in (out / "checkpoints").iterdir() if not p.name.isdigit()] == []
    assert not (out / ".lock").exists()
    # 3. resume to the end: byte-identical results to the uninterrupted run
    res = _cli(*args, "--resume")
    assert res.returncode == 0, res.stderr
    assert "resumed from the checkpoint after chunk" in res.stdout
    assert (out / "results.csv").read_bytes() == (ref_dir / "results.csv").read_bytes()
    kept = [p.name for p in (out / "checkpoints").iterdir() if p.name.isdigit()]
    assert len(kept) <= 2  # sweep.keep_checkpoints
    # a different config is refused, naming the field, before anything compiles (in this
    # process: the refusal reads the checkpoint, not the devices)
    capsys.readouterr()
    assert sweep_lib.main([*args, "--resume", "--seeds", "3"]) == 2
    captured = capsys.readouterr()
    assert "sweep.seeds = 2" in captured.err and "compiled" not in captured.out


def _tiny(episodes, **sweep_fields):
    cfg = config_lib.load(TINY)
    s = dataclasses.replace(cfg.sweep, episodes=episodes, chunk_episodes=1, **sweep_fields)
    return config_lib.validate(dataclasses.replace(cfg, sweep=s))


def _stop_after(n):
    calls = []
    return lambda: calls.append(1) or len(calls) >= n


def test_a_corrupt_newest_checkpoint_falls_back_to_an_intact_one_identically(tmp_path):
    import shutil

    cfg = _tiny(4, checkpoint_every=1)
    quiet = {"progress": False, "log": lambda *_: None}
    whole = sweep_lib.run(cfg, **quiet)
    with pytest.raises(sweep_lib.SweepInterruptedError):
        sweep_lib.run(cfg, out_dir=tmp_path / "flip", stop_requested=_stop_after(3), **quiet)
    shutil.copytree(tmp_path / "flip", tmp_path / "truncate")
    for damage in ("flip", "truncate"):
        newest = tmp_path / damage / "checkpoints" / "3"
        largest = max(newest.glob("*.npy"), key=lambda p: p.stat().st_size)
        data = bytearray(largest.read_bytes())
        if damage == "flip":
            mid = len(data) // 2
            data[mid : mid + 64] = bytes(b ^ 0xFF for b in data[mid : mid + 64])
        else:
            data = data[: len(data) // 2]
        largest.write_bytes(bytes(data))
        logs = []
        out = sweep_lib.run(cfg, out_dir=tmp_path / damage, resume=True, progress=False,
                            log=logs.append)
        warned = [line for line in logs if "corrupt or incomplete" in line]
        assert len(warned) == 1 and "chunk 3" in warned[0] and largest.name in warned[0]
        assert "resumed from the checkpoint after chunk 2 of 4" in logs
        for name, value in whole.metrics.items():
            np.testing.assert_array_equal(out.metrics[name], value, err_msg=name)


def test_a_full_disk_at_a_checkpoint_is_one_line_exit_4_and_keeps_the_older_one(
        tmp_path, capsys, monkeypatch):
    import errno

    writes = []
    original = sweep_checkpoint._write_array

    def fills_up(path, a):
        writes.append(path)
        if "/.2.tmp/" in str(path):
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
        original(path, a)

    monkeypatch.setattr(sweep_checkpoint, "_write_array", fills_up)
    out = tmp_path / "out"
    code = sweep_lib.main([TINY, "--out", str(out), "--no-progress", "--no-figures",
                           "--episodes", "4", "--checkpoint-every", "1"])
    err = capsys.readouterr().err.strip()
    assert code == 4, err  # cli.DISK_ERROR
    assert len(err.splitlines()) == 1 and "No space left on device" in err
    assert "checkpoint after chunk 2" in err and str(out / "checkpoints" / ".2.tmp") in err
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == ["1"]
    sweep_checkpoint.load_step(out / "checkpoints", 1)  # intact
    # not finished: no meta.json; the live results.csv holds the finished chunks only
    assert not (out / "meta.json").exists()
    assert results.read_csv(out)["episode"].max() < 4


def test_a_busy_output_folder_is_refused_naming_the_running_sweep(tmp_path, capsys):
    from corerl_jax.sweep import outdir

    (tmp_path / "results.csv").write_text("the running sweep's\n")
    with outdir.locked(tmp_path, command="the first sweep"):
        for extra in ([], ["--resume"], ["--overwrite"]):
            t0 = time.monotonic()
            assert sweep_lib.main([TINY, "--out", str(tmp_path), "--no-progress", *extra]) == 2
            err = capsys.readouterr().err.strip()
            assert len(err.splitlines()) == 1 and time.monotonic() - t0 < 60
            assert f"is in use by pid {os.getpid()} on " in err and "the first sweep" in err
    assert (tmp_path / "results.csv").read_text() == "the running sweep's\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results.csv"]


def test_existing_results_need_resume_or_overwrite_and_out_must_be_writable(capsys, tmp_path):
    ref_dir = tmp_path / "done"
    ref_dir.mkdir()
    (ref_dir / "results.csv").write_text("results of an earlier sweep\n")
    before = (ref_dir / "results.csv").read_bytes()
    assert sweep_lib.main([TINY, "--out", str(ref_dir), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "already holds results.csv" in err and "--overwrite" in err
    assert (ref_dir / "results.csv").read_bytes() == before
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert sweep_lib.main([TINY, "--out", str(blocker / "sub"), "--no-progress"]) == 2
    assert "is not writable" in capsys.readouterr().err
    assert sweep_lib.main([TINY, "--out", str(tmp_path / "fresh"), "--resume"]) == 2
    assert "no complete checkpoint" in capsys.readouterr().err


def test_a_diverging_run_is_flagged_and_isolated(small_grid, monkeypatch):
    cfg = _grid(2, [0])  # lam=0, adaptive x 2 seeds, 2 episodes
    normal = small_grid[2]
    original = grid_lib.hparams

    def absurd_lr_for_one_run(cfg, vs):
        hp = original(cfg, vs)
        lr = hp.critic_lr.copy()
        if lr.shape[0] == 4:  # the grid (not the one-run shape probe of make_plan)
            lr[2] = 1e30  # variant adaptive, seed 0
        return hp.replace(critic_lr=lr)

    monkeypatch.setattr(grid_lib, "hparams", absurd_lr_for_one_run)
    logs = []
    broken = sweep_lib.run(cfg, progress=False, log=logs.append)
    d = broken.metrics["diverged"]
    assert d[1, 0, -1] == 1 and d.sum() == d[1, 0].sum()  # only that run is flagged
    assert "warning: 1 of 4 runs diverged" in logs[-2]  # then what went non-finite first
    assert logs[-1].startswith("warning: non-finite first: the ")
    assert "adaptive seed 0 (episode " in logs[-1]
    assert "NaN too" not in logs[-1]  # the prior's episode stayed finite: not the env
    for name in ("episode_return", "prior_return", "lam_mean"):
        a, b = normal.metrics[name], broken.metrics[name]
        mask = np.ones(a.shape, bool)
        mask[1, 0] = False
        np.testing.assert_array_equal(a[mask], b[mask], err_msg=name)  # the others: unaffected
    summary = {r["variant"]: r for r in stats.summarize(sweep_lib.result_columns(broken))}
    assert summary["adaptive"]["n_seeds"] == 1 and summary["lam=0"]["n_seeds"] == 2
    assert np.isfinite(summary["adaptive"]["final_mean_improvement"])
