"""A running sweep's outputs (corerl_jax.sweep.live) and the trackers (sweep/trackers.py).

Built on a stand-in sweep (the tiny config's grid, random metrics): no program compiles.
Each tracker is read back with its library's own reader; MLflow and W&B take tens of
seconds to start here and carry the ``slow`` marker.
"""

import dataclasses
import json
import math
import types

import numpy as np
import pytest

from corerl_jax import config as config_lib
from corerl_jax import grid as grid_lib
from corerl_jax.outputs import results
from corerl_jax.sweep import live, trackers
from corerl_jax.sweep.rows import result_columns

TINY = "tests/configs/tiny.yaml"
SCALARS = ("episode_return", "prior_return", "improvement", "lam_mean", "eval_return",
           "diverged")


def fake_sweep(seeds=2, lams=(0.0, 4.0), adaptive=True, episodes=7, chunk=2, log=()):
    """A ``Prepared`` stand-in (what LiveOutputs reads) and its metrics, all episodes run."""
    cfg = config_lib.load(TINY)
    s = dataclasses.replace(cfg.sweep, seeds=seeds, lams=tuple(lams), adaptive=adaptive,
                            episodes=episodes, chunk_episodes=chunk, log=tuple(log))
    cfg = config_lib.validate(dataclasses.replace(cfg, sweep=s))
    vs = grid_lib.variants(cfg)
    n_runs, n_chunks = len(vs) * seeds, math.ceil(episodes / chunk)
    shapes = {**dict.fromkeys(SCALARS, ()), "probe_u_mix": (3, 1)}
    agent = types.SimpleNamespace(metric_names=tuple(shapes), metric_shape=shapes.__getitem__)
    plan = types.SimpleNamespace(points=[{}], variants=vs, n_runs=n_runs)
    sw = types.SimpleNamespace(cfg=cfg, plan=plan, agent=agent, chunk=chunk, n_chunks=n_chunks,
                               env=types.SimpleNamespace(episode_steps=10))
    rng = np.random.default_rng(0)
    full = {k: rng.normal(size=(n_runs + 1, n_chunks * chunk, *shape)).astype(np.float32)
            for k, shape in shapes.items()}  # one padding row, as on two devices
    full["diverged"][:] = 0
    full["diverged"][1, 3:] = 1  # run 1 diverges at episode 3
    full["eval_return"][:, 1::2] = np.nan
    return sw, full


def stack_metrics(sw, full, log=None):
    """The whole sweep's metrics ``[V, S, E]`` as ``runner.stack_metrics`` gives them:
    padding and the last chunk's extra episodes cut, ``diverged`` carried forward."""
    n, seeds, n_ep = sw.plan.n_runs, sw.cfg.sweep.seeds, sw.cfg.sweep.episodes
    out = {k: v[:n, :n_ep].reshape(n // seeds, seeds, n_ep, *v.shape[2:])
           for k, v in full.items()}
    out["diverged"] = np.maximum.accumulate(out["diverged"], axis=-1)
    return out


def _empty(full):
    return {k: np.full_like(v, np.nan) for k, v in full.items()}


def _final_lines(sw, full, tmp_path):
    """results.csv of the whole sweep as write_outputs writes it, split into lines."""
    stacked = stack_metrics(sw, full, log=lambda *_: None)
    out = types.SimpleNamespace(cfg=sw.cfg, variants=sw.plan.variants, points=sw.plan.points,
                                metrics=stacked)
    path = results.write_csv(tmp_path / "final.csv", result_columns(out))
    return path.read_text().splitlines(keepends=True)


def test_results_csv_after_each_chunk_holds_the_finished_episodes_rows(tmp_path,
                                                                       monkeypatch):
    monkeypatch.setattr(live, "REWRITE_BUDGET", 0)  # these chunks take no time: no wait
    sw, full = fake_sweep()
    final = _final_lines(sw, full, tmp_path)
    gathered = _empty(full)
    out = live.LiveOutputs(sw, tmp_path, gathered, start=0)
    for c in range(sw.n_chunks):
        cols = slice(c * sw.chunk, (c + 1) * sw.chunk)
        for k in gathered:
            gathered[k][:, cols] = full[k][:, cols]
        out.chunk_done(c, gathered)
        done = min((c + 1) * sw.chunk, sw.cfg.sweep.episodes)
        episode = final[0].split(",").index("episode")
        expected = [final[0]] + [ln for ln in final[1:] if int(ln.split(",")[episode]) < done]
        assert (tmp_path / "results.csv").read_text() == "".join(expected), c
        progress = json.loads((tmp_path / "progress.json").read_text())
        assert (progress["chunks_done"], progress["episodes_done"]) == (c + 1, done)
        assert progress["episodes"] == 7 and progress["chunks"] == 4
        if c == 0:  # the figures of a running sweep: its first two episodes
            from corerl_jax.outputs import plot

            assert plot.running_note(tmp_path).startswith("sweep running: 2 of 7")
            assert all(p.stat().st_size > 0 for p in plot.plot_dir(tmp_path, smooth=1))
    assert (tmp_path / "results.csv").read_text() == "".join(final)  # episode 7 cut off
    assert progress["eta_seconds"] == 0


def test_a_resumed_sweep_starts_from_the_checkpoint_rows_and_rewrites_are_budgeted(
        tmp_path, monkeypatch):
    sw, full = fake_sweep()
    final = _final_lines(sw, full, tmp_path)
    gathered = _empty(full)
    for k in gathered:  # a checkpoint after chunk 2 of 4 holds episodes 0..3
        gathered[k][:, :4] = full[k][:, :4]
    monkeypatch.setattr(live, "REWRITE_BUDGET", 1e9)  # any write "took" too long: wait
    out = live.LiveOutputs(sw, tmp_path, gathered, start=2)
    out.write_seconds = 1.0
    for k in gathered:
        gathered[k][:, 4:6] = full[k][:, 4:6]
    out.chunk_done(2, gathered)  # the first write is never held back
    out.chunk_done(2, gathered)
    written = (tmp_path / "results.csv").stat().st_mtime_ns
    for k in gathered:
        gathered[k][:, 6:] = full[k][:, 6:]
    out.next_write = float("inf")
    out.chunk_done(3, gathered)  # the last chunk is always written
    assert (tmp_path / "results.csv").read_text() == "".join(final)
    assert (tmp_path / "results.csv").stat().st_mtime_ns >= written


def test_progress_json_counts_only_the_episodes_results_csv_holds(tmp_path, monkeypatch):
    # the rewrite of results.csv is rate-limited: progress.json (and the figures' "N of M
    # episodes in results.csv") must not count a chunk whose rows are not written yet
    sw, full = fake_sweep()
    monkeypatch.setattr(live, "REWRITE_BUDGET", 1e9)  # any write "took" too long: wait
    gathered = _empty(full)
    out = live.LiveOutputs(sw, tmp_path, gathered, start=0)
    for c in range(2):
        cols = slice(c * sw.chunk, (c + 1) * sw.chunk)
        for k in gathered:
            gathered[k][:, cols] = full[k][:, cols]
        out.write_seconds = 1.0
        out.chunk_done(c, gathered)  # chunk 0 is written, chunk 1 is held back
        rows = len((tmp_path / "results.csv").read_text().splitlines()) - 1
        progress = json.loads((tmp_path / "progress.json").read_text())
        assert progress["chunks_done"] == c + 1
        assert progress["episodes_done"] * sw.plan.n_runs == rows == 2 * sw.plan.n_runs, c
    from corerl_jax.outputs import plot

    assert plot.running_note(tmp_path).startswith("sweep running: 2 of 7")


def _tb_scalars(path, tag):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(path), size_guidance={"scalars": 0})
    acc.Reload()
    return acc, [(e.step, e.value) for e in acc.Scalars(tag)]


def _summary_records(sw):
    return [{"variant": v.name, "lam_mode": v.lam_mode, "lam": v.lam, "final_mean": 10.0 * i,
             "final_mean_low": 10.0 * i - 1, "final_mean_high": 10.0 * i + 1}
            for i, v in enumerate(sw.plan.variants)]


def _log_in_two_sessions(sw, full, tmp_path, between=lambda: None):
    """Chunks 0-2 (episodes 0..5), a stop, then a resume from the checkpoint after
    chunk 1 (episodes 0..3): episodes 4 and 5 are logged again by the second session.
    ``between()`` runs after the stop."""
    stacked = stack_metrics(sw, full, log=lambda *_: None)
    first = trackers.Trackers(sw.cfg, sw.plan, tmp_path, resume=False)
    for e0 in (0, 2, 4):
        first.log_episodes({k: v[..., e0:e0 + 2] for k, v in stacked.items()}, e0)
    first.close()
    between()
    second = trackers.Trackers(sw.cfg, sw.plan, tmp_path, resume=True)
    for e0 in (4, 6):
        second.log_episodes({k: v[..., e0:e0 + 2] for k, v in stacked.items()}, e0)
    second.finish(_summary_records(sw))
    return stacked


def test_tensorboard_one_run_per_variant_and_seed_each_episode_once_across_a_resume(tmp_path):
    pytest.importorskip("tensorboard")
    sw, full = fake_sweep(adaptive=False, log=("tensorboard",))
    stacked = _log_in_two_sessions(sw, full, tmp_path)
    runs = sorted(p.name for p in (tmp_path / "tensorboard").iterdir())
    assert runs == ["lam=0_seed0", "lam=0_seed1", "lam=4_seed0", "lam=4_seed1"]
    acc, points = _tb_scalars(tmp_path / "tensorboard" / "lam=4_seed1", "improvement")
    assert [s for s, _ in points] == list(range(7))  # no duplicate, none missing
    np.testing.assert_allclose([v for _, v in points], stacked["improvement"][1, 1],
                               rtol=1e-6)
    _, div = _tb_scalars(tmp_path / "tensorboard" / "lam=0_seed1", "diverged")
    assert [v for _, v in div] == [0, 0, 0, 1, 1, 1, 1]  # once diverged, flagged
    _, rec = _tb_scalars(tmp_path / "tensorboard" / "lam=4_seed0", "summary/final_mean_low")
    assert rec == [(6, 9.0)]  # at the last episode's step
    _, best = _tb_scalars(tmp_path / "tensorboard" / "lam=0_seed0", "summary/recommended_lam")
    assert best == [(6, 4.0)]  # lam=4 has the better lower bound
    assert acc.PluginTagToContent("hparams")  # the run's params, as TensorBoard's hparams


def test_a_missing_tracker_library_is_a_one_line_error(monkeypatch, tmp_path):
    import importlib

    real = importlib.import_module

    def no_mlflow(name, *args):
        if name.startswith("mlflow"):
            raise ImportError(name)
        return real(name, *args)

    monkeypatch.setattr(importlib, "import_module", no_mlflow)
    sw, _ = fake_sweep(log=("mlflow",))
    with pytest.raises(config_lib.ConfigError, match=r"mlflow.*pip install 'corerl-jax\[trackers"):
        trackers.Trackers(sw.cfg, sw.plan, tmp_path, resume=False)
    monkeypatch.setattr("importlib.util.find_spec", lambda name: None)
    with pytest.raises(config_lib.ConfigError, match=r"mlflow.*pip install 'corerl-jax\[trackers"):
        trackers.check_installed(["tensorboard", "mlflow"])  # before compiling: no import


def test_sweep_log_names_are_checked():
    cfg = config_lib.load(TINY)
    bad = dataclasses.replace(cfg, sweep=dataclasses.replace(cfg.sweep, log=("tensorbored",)))
    with pytest.raises(config_lib.ConfigError, match=r"sweep\.log: expected .*tensorboard"):
        config_lib.validate(bad)


@pytest.mark.slow
def test_mlflow_runs_read_back_from_a_sqlite_store(tmp_path, monkeypatch):
    pytest.importorskip("mlflow")
    from mlflow.tracking import MlflowClient

    monkeypatch.delenv("MLFLOW_TRACKING_URI", raising=False)
    sw, full = fake_sweep(adaptive=False, log=("mlflow",))
    def stopped():  # a stopped sweep's runs are not FINISHED
        client = MlflowClient(tracking_uri=f"sqlite:///{tmp_path / 'mlflow.db'}")
        exp = client.get_experiment_by_name("corerl_jax")
        assert {r.info.status for r in client.search_runs([exp.experiment_id])} == {"KILLED"}

    stacked = _log_in_two_sessions(sw, full, tmp_path, stopped)
    client = MlflowClient(tracking_uri=f"sqlite:///{tmp_path / 'mlflow.db'}")
    exp = client.get_experiment_by_name("corerl_jax")
    runs = {r.info.run_name: r for r in client.search_runs([exp.experiment_id])}
    assert sorted(runs) == ["lam=0_seed0", "lam=0_seed1", "lam=4_seed0", "lam=4_seed1"]
    r = runs["lam=4_seed1"]
    assert r.data.params["lam"] == "4.0" and r.data.params["seed"] == "1"
    assert r.data.params["config.sweep.episodes"] == "7" and r.info.status == "FINISHED"
    history = sorted((m.step, m.value) for m in client.get_metric_history(r.info.run_id,
                                                                         "improvement"))
    assert [s for s, _ in history] == list(range(7))
    np.testing.assert_allclose([v for _, v in history], stacked["improvement"][1, 1],
                               rtol=1e-6)
    assert r.data.metrics["summary/recommended_lam"] == 4.0
    summary = client.get_metric_history(r.info.run_id, "summary/final_mean")
    assert [m.step for m in summary] == [6]  # the last episode's step


@pytest.mark.slow
def test_wandb_offline_writes_one_run_per_variant_and_seed(tmp_path, monkeypatch):
    """W&B 0.32 has no Python reader of its offline run files (the .wandb log is read by
    its Go core at ``wandb sync``): this checks the run folders and their ids only."""
    pytest.importorskip("wandb")
    monkeypatch.setenv("WANDB_MODE", "offline")
    sw, full = fake_sweep(adaptive=False, log=("wandb",))
    stacked = stack_metrics(sw, full, log=lambda *_: None)
    t = trackers.Trackers(sw.cfg, sw.plan, tmp_path, resume=False)
    t.log_episodes(stacked, 0)
    t.finish(_summary_records(sw))
    group = json.loads((tmp_path / "trackers.json").read_text())["backends"]["wandb"]["group"]
    runs = sorted((tmp_path / "wandb").glob("offline-run-*"))
    assert sorted(p.name.rpartition("-")[2] for p in runs) == ["0", "1", "2", "3"]
    assert all(p.name.endswith(f"{group}-{p.name.rpartition('-')[2]}") for p in runs)
    assert all(any(p.glob("*.wandb")) for p in runs)
