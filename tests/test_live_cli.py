"""Live outputs, trackers and the Python API on a real sweep; start-up imports.

The sweeps carry the ``cli`` marker (``python -m pytest -q -m cli tests/test_live_cli.py``);
the start-up test (which modules ``--help`` and a bad config import) is a default one.
"""

import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
TINY = "tests/configs/tiny.yaml"
HEAVY = ("brax", "mujoco", "envs_jax.brax_adapter", "envs_jax.playground_adapter",
         "envs_jax.racecar", "envs_jax.car_following", "tensorboardX", "mlflow", "wandb")


def test_help_a_config_error_and_a_cartpole_setup_import_no_brax_nor_mujoco(tmp_path):
    """One fresh interpreter, steps in order; after each, the heavy modules imported so far."""
    bad = tmp_path / "bad.yaml"
    bad.write_text("algo: ddpg\nenv: {name: cartpole}\nsweep: {seeds: 0}\n")
    code = f"""
import sys
from corerl_jax import cli
heavy = lambda: sorted(m for m in sys.modules if m.split('.')[0] in {HEAVY!r} or m in {HEAVY!r})
def main(argv):
    try:
        cli.main(argv)
    except SystemExit:
        pass
main(['--help'])
print('help', heavy())
main([{str(bad)!r}, '--out', {str(tmp_path / 'o')!r}])
print('config error', heavy())
from corerl_jax import config
from corerl_jax.sweep import build
cfg = config.load({TINY!r})
build.make_agent(cfg, build.make_env(cfg))
print('cartpole setup', heavy())
import envs_jax
envs_jax.make('racecar')
print('racecar', heavy())
"""
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    res = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True,
                         text=True, timeout=300, check=True)
    lines = [ln for ln in res.stdout.splitlines() if ln.startswith(("help", "config", "cart",
                                                                  "racecar"))]
    assert lines == ["help []", "config error []", "cartpole setup []",
                     "racecar ['envs_jax.racecar']"], res.stdout + res.stderr


def _cli(log_path, *args):
    """The CLI in the background, its output into ``log_path`` (a pipe nobody reads while
    the test polls would fill and block the sweep)."""
    env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"}
    with open(log_path, "w") as log:
        return subprocess.Popen([sys.executable, "-m", "corerl_jax.sweep", *args], cwd=ROOT,
                                env=env, stdout=log, stderr=subprocess.STDOUT, text=True)


@pytest.mark.cli
def test_results_grow_during_a_sweep_and_trackers_get_one_point_per_episode(tmp_path):
    pytest.importorskip("tensorboard")
    pytest.importorskip("mlflow")
    from mlflow.tracking import MlflowClient
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from corerl_jax.outputs import results

    out = tmp_path / "sweep"
    proc = _cli(tmp_path / "sweep.log", TINY, "--out", str(out), "--no-progress",
                "--no-figures", "--seeds", "2", "--lams", "0,4", "--no-adaptive", "--episodes",
                "30", "--chunk-episodes", "3", "--log", "tensorboard,mlflow")
    seen = []  # episodes in results.csv while the sweep ran
    while proc.poll() is None:
        if (out / "results.csv").exists() and not (out / "meta.json").exists():
            seen.append(int(results.read_csv(out)["episode"].max()) + 1)
        time.sleep(0.2)
    log = (tmp_path / "sweep.log").read_text()
    assert proc.returncode == 0, log
    assert "compile 2/2: the chunk program" in log
    assert any(0 < n < 30 for n in seen), seen  # finished chunks' rows before the end
    assert all(n % 3 == 0 for n in seen), seen  # whole chunks only
    final = results.read_csv(out)
    # TensorBoard: 4 runs, one point per episode, the values of results.csv
    runs = sorted(p.name for p in (out / "tensorboard").iterdir())
    assert runs == ["lam=0_seed0", "lam=0_seed1", "lam=4_seed0", "lam=4_seed1"]
    acc = EventAccumulator(str(out / "tensorboard" / "lam=4_seed1"), size_guidance={"scalars": 0})
    acc.Reload()
    rows = (final["variant"] == "lam=4") & (final["seed"] == 1)
    points = acc.Scalars("improvement")
    assert [p.step for p in points] == list(range(30))
    np.testing.assert_allclose([p.value for p in points], final["improvement"][rows], rtol=1e-6)
    # MLflow (its own client on the sqlite store)
    client = MlflowClient(tracking_uri=f"sqlite:///{out / 'mlflow.db'}")
    exp = client.get_experiment_by_name("corerl_jax")
    mruns = client.search_runs([exp.experiment_id])
    assert sorted(r.info.run_name for r in mruns) == runs
    for r in mruns:
        steps = [m.step for m in client.get_metric_history(r.info.run_id, "episode_return")]
        assert sorted(steps) == list(range(30)), r.info.run_name
        assert "summary/final_mean" in r.data.metrics


@pytest.mark.cli
def test_the_python_api_gives_the_csvs_as_dataframes_twice_in_one_process(tmp_path):
    import jax
    import pandas as pd

    import corerl_jax
    from corerl_jax.config import ConfigError

    before = jax.config.jax_compilation_cache_dir
    res = corerl_jax.run(TINY, out=tmp_path / "a", episodes=4, lams=[0, 4], figures=False,
                         progress=False, print_fn=lambda *_: None)
    assert jax.config.jax_compilation_cache_dir == before  # no process-wide change
    expected = pd.read_csv(tmp_path / "a" / "results.csv",
                           keep_default_na=False, na_values=[""])
    pd.testing.assert_frame_equal(res.results, expected, check_dtype=False)
    assert res.finished and res.progress["episodes_done"] == 4
    assert list(res.summary["variant"]) == ["lam=0", "lam=4", "adaptive"]
    again = corerl_jax.run({"algo": "ddpg", "env": {"name": "cartpole"},
                            "prior": {"kind": "hinf"},
                            "sweep": {"seeds": 2, "lams": [0, 4], "episodes": 4,
                                      "chunk_episodes": 1, "eval_every": 2},
                            "ddpg": {"hidden": [16, 16], "buffer_size": 1000,
                                     "batch_size": 16},
                            "mixing": {"warmup_episodes": 2}},
                           out=tmp_path / "b", figures=False, progress=False,
                           print_fn=lambda *_: None)
    pd.testing.assert_frame_equal(again.results, res.results)  # the same sweep, same rows
    loaded = corerl_jax.load(tmp_path / "a")
    pd.testing.assert_frame_equal(loaded.summary, res.summary)
    with pytest.raises(ConfigError, match="unknown override"):
        corerl_jax.run(TINY, out=tmp_path / "c", epsiodes=3)
