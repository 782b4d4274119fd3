"""Grid axes (sweep.axes / --grid): validation before compiling, the host-side grid, and
one sweep with an axis in ONE compiled program with paired keys."""

from __future__ import annotations

import argparse
import dataclasses

import numpy as np
import pytest

from corerl_jax import config as config_lib
from corerl_jax import grid as grid_lib
from corerl_jax import sweep as sweep_lib
from corerl_jax.config import ConfigError
from corerl_jax.learners.ddpg import DDPG
from corerl_jax.outputs import stats
from tests.caches import counted_compiles

TINY = "tests/configs/tiny.yaml"


def _cfg(axes, **sweep):
    cfg = config_lib.load(TINY)
    s = dataclasses.replace(cfg.sweep, axes=axes, **sweep)
    return config_lib.validate(dataclasses.replace(cfg, sweep=s))


@pytest.mark.parametrize(("axes", "message"), [
    ({"ddpg.hidden": [8]}, "sweep.axes: unknown key 'ddpg.hidden'"),
    ({"ppo.clip_eps": [0.2]}, "unknown key 'ppo.clip_eps'; expected one of ['ddpg.actor_lr',"),
    ({"mixing.lam": [1.0]}, "unknown key 'mixing.lam'"),
    ({"ddpg.lam_max": [1.0]}, "sweep.axes: ddpg.lam_max moved; write mixing.lam_max instead"),
    ({"ddpg.lam": [1.0]}, "unknown key 'ddpg.lam'"),
    ({"actor_lr": [1.0]}, "unknown key 'actor_lr'"),
    ({"ddpg.tau": [0.1, 2]}, "sweep.axes.ddpg.tau: value 2.0 is not valid: ddpg.tau:"),
    ({"ddpg.actor_lr": []}, "sweep.axes.ddpg.actor_lr: expected a non-empty list"),
    ({"ddpg.actor_lr": [1e-3, 1e-3]}, "values must be distinct"),
    ({"ddpg.actor_lr": ["fast"]}, "sweep.axes.ddpg.actor_lr[0]: expected a number"),
    ({"mixing.warmup_episodes": [1.5]},
     "sweep.axes.mixing.warmup_episodes[0]: expected an int"),
    ({"mixing.lam_c": [-1.0]}, "sweep.axes.mixing.lam_c: value -1.0 is not valid: mixing.lam_c:"),
])
def test_bad_key_or_value_is_a_one_line_config_error(axes, message):
    with pytest.raises(ConfigError) as e:
        _cfg(axes)
    assert message in str(e.value) and "\n" not in str(e.value)


def test_cli_grid_flag_is_parsed_typed_and_repeatable():
    p = sweep_lib.build_parser()
    args = p.parse_args([TINY, "--grid", "ddpg.actor_lr=1e-4,1e-3", "--grid",
                         "mixing.warmup_episodes=1,3"])
    cfg = sweep_lib.apply_overrides(config_lib.load(TINY), args)
    assert cfg.sweep.axes == {"ddpg.actor_lr": (1e-4, 1e-3), "mixing.warmup_episodes": (1, 3)}
    assert config_lib.to_dict(cfg)["sweep"]["axes"]["ddpg.actor_lr"] == [1e-4, 1e-3]
    with pytest.raises(SystemExit):
        p.parse_args([TINY, "--grid", "ddpg.actor_lr"])
    with pytest.raises(ConfigError, match=r"ddpg\.gamma: value 3\.0"):
        sweep_lib.apply_overrides(config_lib.load(TINY),
                                  p.parse_args([TINY, "--grid", "ddpg.gamma=0.9,3"]))
    with pytest.raises(ConfigError, match=r"^sweep.axes: ddpg.warmup_episodes moved; write"
                                          r" mixing.warmup_episodes instead$"):
        sweep_lib.apply_overrides(config_lib.load(TINY), p.parse_args(
            [TINY, "--grid", "ddpg.warmup_episodes=1,3"]))
    assert isinstance(sweep_lib._parse_axis("a.b=1"), tuple)
    with pytest.raises(argparse.ArgumentTypeError):
        sweep_lib._parse_axis("=1")


def test_hparams_are_point_major_with_each_value_in_place():
    cfg = _cfg({"ddpg.actor_lr": [1e-4, 1e-3], "mixing.lam_max": [5.0, 9.0]}, seeds=3)
    vs = grid_lib.variants(cfg)  # lam=0, lam=4, adaptive
    points = grid_lib.axis_points(cfg)
    assert points == [{"ddpg.actor_lr": a, "mixing.lam_max": m}
                      for a in (1e-4, 1e-3) for m in (5.0, 9.0)]
    hp = grid_lib.hparams(cfg, vs)
    n = len(points) * len(vs) * 3
    assert hp.actor_lr.shape == (n,)
    g = np.arange(n)
    k, v = g // (len(vs) * 3), (g // 3) % len(vs)
    np.testing.assert_allclose(hp.actor_lr, np.float32([points[i]["ddpg.actor_lr"] for i in k]))
    np.testing.assert_allclose(hp.mixing.lam_max, [points[i]["mixing.lam_max"] for i in k])
    np.testing.assert_array_equal(hp.mixing.adaptive, v == 2)
    assert hp.mixing.adaptive.dtype == bool and hp.actor_lr.dtype == np.float32
    assert hp.hidden == cfg.ddpg.hidden  # static fields: the config's, not stacked
    np.testing.assert_allclose(hp.mixing.lam, np.where(v == 1, 4.0, 0.0))
    np.testing.assert_allclose(hp.critic_lr, cfg.ddpg.critic_lr)  # not an axis: unchanged
    # paired keys: the seed index only, whatever the point and variant
    np.testing.assert_array_equal(grid_lib.seed_indices(cfg, len(points) * len(vs)), g % 3)


@pytest.fixture(scope="module")
def axis_sweep():
    """A 2-point (mixing.lam_max) x (lam=0, adaptive) x 2 seeds x 3 episodes sweep, its
    compiles counted."""
    cfg = _cfg({"mixing.lam_max": [3.0, 12.0]}, seeds=2, lams=(0.0,), episodes=3,
               chunk_episodes=1)  # tiny.yaml: 2 warm-up episodes at lam_warmup, then adaptive
    env = sweep_lib.make_env(cfg)
    # warm-up, as in test_sweep: the prior's host-side synthesis and the plan's shapes
    # compile op by op once per process
    sweep_lib.make_plan(cfg, sweep_lib.make_agent(cfg, env))
    sweep_lib.make_prior(cfg, env)
    traced = []
    original = DDPG.run_chunk

    def counting(self, *args):
        traced.append(1)
        return original(self, *args)

    DDPG.run_chunk = counting
    try:
        with counted_compiles() as count:
            out = sweep_lib.run(cfg, progress=False, log=lambda *_: None, compile_cache=False)
    finally:
        DDPG.run_chunk = original
    return len(count), len(traced), out


def test_an_axis_runs_in_one_program_with_paired_keys(axis_sweep, tmp_path):
    n_compiles, n_traced, out = axis_sweep
    assert n_traced == 1 and n_compiles == 2  # init + chunk, as without axes
    assert out.metrics["improvement"].shape == (2 * 2, 2, 3)  # [K*V, S, E]
    cols = sweep_lib.result_columns(out)
    assert len(cols["seed"]) == 2 * 2 * 2 * 3
    np.testing.assert_array_equal(cols["mixing.lam_max"], np.repeat([3.0, 12.0], 12))
    ad = np.asarray(cols["lam_mode"]) == "adaptive"
    np.testing.assert_array_equal(cols["lam_max"][ad], cols["mixing.lam_max"][ad])
    assert np.all(np.isnan(cols["lam_max"][~ad]))
    # lam=0 never reads lam_max: its runs are the same at both points (same keys)
    m = out.metrics
    np.testing.assert_allclose(m["episode_return"][0], m["episode_return"][2], rtol=1e-6)
    # the prior from the same initial states in every cell of a seed
    for c in range(1, 4):
        np.testing.assert_allclose(m["prior_return"][c], m["prior_return"][0], rtol=1e-6)
    # the adaptive cap is a traced value: it changes the adaptive runs after the warm-up
    np.testing.assert_allclose(m["lam_mean"][1, :, :2], m["lam_mean"][3, :, :2])
    assert np.all(m["lam_mean"][1, :, 2] <= 3.0 + 1e-5)
    assert not np.allclose(m["lam_mean"][1, :, 2], m["lam_mean"][3, :, 2])
    recs = stats.cell_summary(cols)
    assert [(r["mixing.lam_max"], r["variant"]) for r in recs] == [
        (3.0, "lam=0"), (3.0, "adaptive"), (12.0, "lam=0"), (12.0, "adaptive")]
    paths = sweep_lib.write_outputs(out, tmp_path, figures=False)
    assert tmp_path / "summary.csv" in paths
    assert "mixing.lam_max" in (tmp_path / "summary.csv").read_text().splitlines()[0]
    from corerl_jax.outputs import plot

    figures = {p.name for p in plot.plot_dir(tmp_path)}
    assert figures == {"axis_mixing.lam_max.png", "heatmap_mixing.lam_max.png",
                       "improvement_mixing.lam_max=3.png",
                       "improvement_mixing.lam_max=12.png", "lambda_tradeoff_mixing.lam_max=3.png",
                       "lambda_tradeoff_mixing.lam_max=12.png"}
    assert (tmp_path / "axis_mixing.lam_max.png").stat().st_size > 10_000
    record = sweep_lib.checkpoint_record(out.cfg, sweep_lib.make_plan(
        out.cfg, sweep_lib.make_agent(out.cfg, sweep_lib.make_env(out.cfg))))
    assert record["config"]["sweep"]["axes"] == {"mixing.lam_max": [3.0, 12.0]}


def test_a_prior_value_that_cannot_be_built_is_refused_naming_it():
    cfg = _cfg({"prior.model_error": [-1.5]})
    env = sweep_lib.make_env(cfg)
    with pytest.raises(ConfigError, match=r"prior at prior\.model_error=-1\.5 cannot be built"):
        sweep_lib.make_priors(cfg, env, grid_lib.axis_points(cfg))
    with pytest.raises(ConfigError, match=r"sweep\.axes\.prior\.model_error\[0\]: expected a"):
        _cfg({"prior.model_error": ["bad"]})
    with pytest.raises(ConfigError, match=r"or prior\.OPTION"):
        _cfg({"prior.": [1.0]})


def test_a_prior_axis_is_data_of_one_program_and_matches_a_sweep_without_it():
    kw = {"seeds": 2, "lams": (0.0, 4.0), "adaptive": False, "episodes": 2,
          "chunk_episodes": 1}
    cfg = _cfg({"prior.model_error": [0.0, 0.6]}, **kw)
    env = sweep_lib.make_env(cfg)
    sweep_lib.make_plan(cfg, sweep_lib.make_agent(cfg, env))  # warm-up, as above
    sweep_lib.make_priors(cfg, env, grid_lib.axis_points(cfg))
    with counted_compiles() as count:
        out = sweep_lib.run(cfg, progress=False, log=lambda *_: None, compile_cache=False)
    assert len(count) == 2  # init + chunk: the priors are data, not programs
    m = out.metrics  # cells: (0, lam=0), (0, lam=4), (0.6, lam=0), (0.6, lam=4)
    np.testing.assert_allclose(m["episode_return"][0], m["episode_return"][2], rtol=1e-6)
    assert not np.allclose(m["prior_return"][0], m["prior_return"][2])
    assert not np.allclose(m["episode_return"][1], m["episode_return"][3])
    cols = sweep_lib.result_columns(out)
    np.testing.assert_array_equal(np.unique(cols["prior.model_error"]), [0.0, 0.6])
    # the point model_error=0.6 is the sweep whose config has that prior (same keys)
    base = config_lib.load(TINY)
    single = config_lib.validate(dataclasses.replace(
        base, prior=dataclasses.replace(base.prior, options={"model_error": 0.6}),
        sweep=dataclasses.replace(base.sweep, **kw)))
    ref = sweep_lib.run(single, progress=False, log=lambda *_: None, compile_cache=False)
    for name in ("episode_return", "prior_return", "lam_mean"):
        np.testing.assert_allclose(m[name][2:], ref.metrics[name], rtol=1e-5, err_msg=name)


def test_resume_with_axes_is_identical_and_other_axes_are_refused(axis_sweep, tmp_path):
    from corerl_jax.runtime import checkpoint

    _, _, ref = axis_sweep
    with pytest.raises(sweep_lib.SweepInterruptedError):
        sweep_lib.run(ref.cfg, progress=False, log=lambda *_: None, out_dir=tmp_path,
                      stop_requested=lambda: True, compile_cache=False)
    other = _cfg({"mixing.lam_max": [3.0, 13.0]}, seeds=2, lams=(0.0,), episodes=3,
                 chunk_episodes=1)
    with pytest.raises(checkpoint.ResumeError):
        sweep_lib.run(other, progress=False, log=lambda *_: None, out_dir=tmp_path,
                      resume=True, compile_cache=False)
    out = sweep_lib.run(ref.cfg, progress=False, log=lambda *_: None, out_dir=tmp_path,
                        resume=True, compile_cache=False)
    for name in ("episode_return", "prior_return", "lam_mean"):
        np.testing.assert_array_equal(out.metrics[name], ref.metrics[name], err_msg=name)
