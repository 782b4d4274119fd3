"""Bring your own system: an env and a prior from outside the package, by config alone.

``tests/byo_system.py`` plays the user's module; nothing in the package names it.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs_jax
from corerl_jax import config as config_lib
from corerl_jax import extend
from corerl_jax import sweep as sweep_lib
from corerl_jax.config import ConfigError
from corerl_jax.priors import cartpole as cartpole_priors
from corerl_jax.priors import from_sim
from corerl_jax.priors.linear import lqr_gain

ROOT = Path(__file__).resolve().parents[1]
ENV = "tests.byo_system:TorquePendulum"
PRIOR = "tests.byo_system:make_prior"
TINY = """\
algo: ddpg
env:
  name: {env}
  params: {{mass: 1.2}}
prior:
  kind: {prior}
  options: {{kp: 20.0, kd: 5.0}}
sweep:
  seeds: 2
  lams: [0, 4]
  adaptive: true
  episodes: 4
  chunk_episodes: 2
  eval_every: 2
mixing:
  warmup_episodes: 1
ddpg:
  hidden: [8, 8]
  buffer_size: 500
  batch_size: 8
"""


@pytest.fixture(autouse=True)
def _repo_on_path(monkeypatch):
    monkeypatch.syspath_prepend(str(ROOT))  # as `python -m corerl_jax.sweep` from the repo


def test_a_sweep_runs_on_an_env_and_prior_named_by_import_path(tmp_path, capsys):
    cfg = tmp_path / "byo.yaml"
    cfg.write_text(TINY.format(env=ENV, prior=PRIOR))
    out = tmp_path / "out"
    assert sweep_lib.main([str(cfg), "--out", str(out), "--no-progress", "--no-figures"]) == 0
    import csv

    with open(out / "results.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 3 * 2 * 4  # (lam 0, lam 4, adaptive) x 2 seeds x 4 episodes
    assert {r["env"] for r in rows} == {ENV}
    for column in ("episode_return", "prior_return", "improvement", "max_abs_theta"):
        assert all(math.isfinite(float(r[column])) for r in rows), column
    # the user's PD prior ran on the user's env with mass 1.2 (env.params): its returns
    # lie within those of the same prior on that env from 256 initial states
    from corerl_jax.learners.rollout import prior_rollout
    from tests import byo_system

    env = byo_system.TorquePendulum(mass=1.2)
    prior = byo_system.make_prior(env, {"kp": 20.0, "kd": 5.0})
    x0s = jax.vmap(env.sample_initial_state)(jax.random.split(jax.random.PRNGKey(1), 256))
    want = np.asarray(jax.jit(jax.vmap(lambda x0: prior_rollout(
        env, prior, x0, env.action_low, env.action_high)[0]))(x0s))
    got = np.array([float(r["prior_return"]) for r in rows])
    margin = 0.1 * (want.max() - want.min())
    assert want.min() - margin <= got.min() and got.max() <= want.max() + margin


def test_register_from_outside_makes_a_name_configs_can_use(monkeypatch):
    from tests import byo_system

    # the registry is per process: restore it afterwards (other tests list its names)
    monkeypatch.setattr(envs_jax, "_REGISTRY", dict(envs_jax._REGISTRY))
    envs_jax.register("byo_pendulum_test", byo_system.TorquePendulum,
                      priors={"pd": byo_system.make_prior}, overwrite=True)
    env = envs_jax.make("byo_pendulum_test", length=0.5)
    assert float(env.params.length) == 0.5
    assert envs_jax.prior_kinds("byo_pendulum_test")[:1] == ["pd"]
    assert "lqr_from_sim" in envs_jax.prior_kinds("byo_pendulum_test")
    prior = extend.make_prior("byo_pendulum_test", env, "pd", {"kp": 1.0})
    np.testing.assert_allclose(prior(jnp.array([0.1, 0.2])), [-0.1 - 5.0 * 0.2], rtol=1e-6)
    cfg = config_lib.from_dict({"env": {"name": "byo_pendulum_test"}, "prior": {"kind": "pd"}})
    assert cfg.prior.kind == "pd"
    with pytest.raises(ConfigError, match=r"prior.kind: expected one of \['pd'\] for env"):
        config_lib.from_dict({"env": {"name": "byo_pendulum_test"}, "prior": {"kind": "pid"}})
    with pytest.raises(ValueError, match="already registered"):
        envs_jax.register("byo_pendulum_test", byo_system.TorquePendulum)
    with pytest.raises(ValueError, match="not a PureEnv subclass"):
        envs_jax.register("byo_bad", byo_system.NotAnEnv)
    with pytest.raises(ValueError, match="without ':'"):
        envs_jax.register("a:b", byo_system.TorquePendulum)


@pytest.mark.parametrize(("env", "kind", "message"), [
    ("tests.no_such_module:Env", PRIOR, "env: env 'tests.no_such_module:Env': cannot import"),
    ("tests.byo_system:Missing", PRIOR, "has no attribute 'Missing'"),
    ("tests.byo_system:NotAnEnv", PRIOR, "is not a PureEnv subclass"),
    ("tests.byo_system", PRIOR, "unknown env 'tests.byo_system'"),
    (ENV, "tests.byo_system:closure_prior", "the prior must be a pytree of arrays"),
    (ENV, "tests.byo_system:wrong_shape_prior", "expected an action of shape (1,)"),
    (ENV, "tests.byo_system:NOT_CALLABLE", "not callable"),
    (ENV, "tests.byo_system:nope", "has no attribute 'nope'"),
    (ENV, "mpc", "prior.kind: expected one of [] for env"),
    # hooks that break only when traced: named with the user's file and line (issue 32.4)
    ("tests.byo_system:ColumnStateEnv", PRIOR,
     "next_state (tests/byo_system.py:129) returns shape (2, 1) float32, expected the next"
     " physical state, shape (2,)"),
    ("tests.byo_system:PythonIfEnv", PRIOR,
     "terminated (tests/byo_system.py:137) cannot be traced on the declared shapes"),
    ("tests.byo_system:VectorRewardEnv", PRIOR,
     "reward (tests/byo_system.py:145) returns shape (2,) float32, expected a scalar"),
])
def test_bad_paths_and_objects_are_one_line_config_errors(tmp_path, capsys, env, kind, message):
    cfg = tmp_path / "bad.yaml"
    cfg.write_text(TINY.format(env=env, prior=kind))
    assert sweep_lib.main([str(cfg), "--out", str(tmp_path / "o"), "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert message in err
    assert err.count("\n") == 0, err  # one line, no traceback
    assert not (tmp_path / "o" / "results.csv").exists()


@pytest.mark.cli
def test_a_hook_error_is_one_line_and_exit_2_from_the_command_line(tmp_path):
    import subprocess
    import sys
    import time

    cfg = tmp_path / "bad.yaml"
    cfg.write_text(TINY.format(env="tests.byo_system:PythonIfEnv", prior=PRIOR))
    t = time.perf_counter()
    res = subprocess.run([sys.executable, "-m", "corerl_jax.sweep", str(cfg), "--out",
                          str(tmp_path / "o"), "--no-progress"], cwd=ROOT, capture_output=True,
                         text=True, timeout=120, check=False)
    assert res.returncode == 2, res.stderr
    lines = [ln for ln in res.stderr.splitlines() if ln.startswith("error:")]
    assert len(lines) == 1 and "Traceback" not in res.stderr, res.stderr
    assert "terminated (tests/byo_system.py:137)" in lines[0]
    assert "use jnp.where or jax.lax.cond" in lines[0]
    assert time.perf_counter() - t < 60  # before anything compiles


def test_hook_checks_skip_the_built_in_envs_and_pass_the_example():
    from tests import byo_system

    extend.check_hooks(byo_system.TorquePendulum(), ENV)  # the user's example passes
    assert not any(extend._users(envs_jax.make("cartpole"), h) for h in extend.HOOKS)
    assert extend._users(byo_system.PythonIfEnv(), "terminated")
    assert not extend._users(byo_system.PythonIfEnv(), "reset")


@pytest.mark.cli
def test_every_run_diverged_writes_the_files_names_the_env_and_exits_3(tmp_path):
    import subprocess
    import sys

    cfg = tmp_path / "nan.yaml"
    cfg.write_text(TINY.format(env="tests.byo_system:NaNStepEnv", prior=PRIOR))
    out = tmp_path / "o"
    res = subprocess.run([sys.executable, "-m", "corerl_jax.sweep", str(cfg), "--out",
                          str(out), "--no-progress"], cwd=ROOT, capture_output=True,
                         text=True, timeout=300, check=False)
    assert res.returncode == 3, res.stderr
    assert "Traceback" not in res.stderr and "no rows to plot" not in res.stderr
    warnings = [ln for ln in res.stdout.splitlines() if ln.startswith("warning:")]
    assert warnings[0].startswith("warning: every run diverged")
    assert "non-finite first: the env's step" in warnings[1]
    assert "prior_return is NaN too" in warnings[1]
    assert res.stderr.strip().splitlines()[-1].startswith("error: every run diverged")
    import csv

    with open(out / "summary.csv") as f:
        summary = list(csv.DictReader(f))  # a row per cell, no run left in it
    assert [r["variant"] for r in summary] == ["lam=0", "lam=4", "adaptive"]
    assert all(r["n_seeds"] == "0" and r["final_mean"] == "" for r in summary)
    assert (out / "results.csv").exists() and (out / "meta.json").exists()
    assert not (out / "improvement.png").exists()


def test_the_divergence_report_names_what_went_non_finite_first():
    from corerl_jax.sweep import divergence
    from tests import byo_system

    ok = {"prior": True, "step_with_prior": True, "step_at_bounds": True}
    # the env's check against the real hooks: NaN steps are seen, the example is finite
    nan_env, env = byo_system.NaNStepEnv(), byo_system.TorquePendulum()
    prior = byo_system.make_prior(env, {})
    states = jnp.array([[0.1, 0.0], [-0.2, 0.05]])
    assert divergence.probe_check(env, prior, states) == ok
    assert divergence.probe_check(nan_env, prior, states) == {
        "prior": True, "step_with_prior": False, "step_at_bounds": False}
    bad_prior = byo_system.PDPrior(kp=jnp.float32(jnp.nan), kd=jnp.float32(1.0),
                                   u_max=jnp.float32(5.0))
    assert not divergence.probe_check(env, bad_prior, states)["prior"]
    nan = float("nan")
    assert divergence.cause(nan, nan, {**ok, "prior": False}).startswith("the prior:")
    assert divergence.cause(nan, nan, {**ok, "step_at_bounds": False}).startswith(
        "the env's step: ")
    assert divergence.cause(nan, nan, ok).startswith("the env's step or the prior")
    assert divergence.cause(-1.0, nan, ok).startswith("the learner's episode")
    assert divergence.cause(-1.0, -2.0, ok).startswith("the networks")
    # [C=2, S=2, E=3]: cell 1 seed 0 diverges at episode 1 with a finite prior return
    d = np.zeros((2, 2, 3))
    d[1, 0, 1:] = 1
    m = {"diverged": d, "prior_return": np.full((2, 2, 3), -1.0),
         "episode_return": np.where(d > 0, np.nan, -2.0)}
    lines = divergence.report(m, ["lam=0", "adaptive"], ok)
    assert lines == [
        "warning: 1 of 4 runs diverged; diverged runs are left out of the summaries and"
        " figures",
        "warning: non-finite first: the learner's episode: the networks or the env's step"
        " under their actions (prior_return stays finite): adaptive seed 0 (episode 1)"]
    assert not divergence.all_diverged(m) and divergence.report({**m, "diverged": 0 * d},
                                                                 ["a", "b"], ok) == []
    assert divergence.all_diverged({"diverged": np.ones((2, 2, 3))})


def test_sim_priors_on_a_nan_env_blame_the_env_not_the_options():
    from tests import byo_system

    for env, message in ((byo_system.NaNStepEnv(), "gives a non-finite step (NaN or inf in"
                          " next_state or its derivative) at the finite state"),
                         (byo_system.NaNAwayEnv(), "the prior's episodes on the true"
                          " simulator are non-finite")):
        with pytest.raises(ConfigError) as info:
            extend.make_prior(ENV, env, "lqr_from_sim", {"check_states": 16})
        msg = str(info.value)
        assert msg.startswith("prior") and message in msg, msg
        assert "prior.options cannot help" in msg and "change prior.options" not in msg


def test_bad_env_params_and_prior_options_name_the_field(tmp_path):
    cfg = config_lib.from_dict({"env": {"name": ENV, "params": {"mass": 1.0}},
                                "prior": {"kind": PRIOR, "options": {"kq": 1.0}}})
    env = sweep_lib.make_env(cfg)
    with pytest.raises(ConfigError, match=r"prior.options: unknown option\(s\) \['kq'\]"):
        sweep_lib.make_prior(cfg, env)
    with pytest.raises(ConfigError, match=r"env: .*unexpected keyword argument 'volume'"):
        extend.make_env(ENV, {"volume": 2.0})


def test_sim_prior_on_the_cartpole_equals_the_hand_derived_priors():
    # the generic path (crude model by field names, equilibrium by root-find, jacfwd of
    # the env's step) against cartpole_priors.cartpole_prior (its own crude model and linearize)
    env = envs_jax.make("cartpole")
    for kind in ("lqr", "hinf"):
        d = from_sim.synthesize(env, kind, model_error=0.6, check_states=16)
        want = np.asarray(cartpole_priors.cartpole_prior(kind, 0.6).K, np.float64)
        np.testing.assert_allclose(d.K, want, rtol=2e-3)
        np.testing.assert_allclose(d.x_eq, 0.0, atol=1e-4)
        assert d.report.ok, d.report.summary()
        obs = jnp.array([0.01, -0.02, 0.1, 0.05])
        np.testing.assert_allclose(d.prior(obs), np.clip(want @ np.asarray(obs), -10, 10),
                                   rtol=2e-3)


def test_sim_prior_of_the_user_env_matches_the_linearization_by_hand():
    from tests import byo_system

    env = byo_system.TorquePendulum()
    d = from_sim.synthesize(env, "lqr", model_error=0.5, check_states=16)
    # crude model: mass and length x 1.5; A, B of the Euler step at theta = 0 by hand
    m, ln, g, b, dt = 1.5, 1.5, 9.8, 0.1, 0.05
    A = np.array([[1.0, dt], [dt * g / ln, 1.0 - dt * b]])
    B = np.array([[0.0], [dt / (m * ln**2)]])
    np.testing.assert_allclose(d.A, A, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(d.B, B, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(d.K, lqr_gain(A, B, np.eye(2), np.eye(1)), rtol=1e-4)
    assert d.open_loop_radius > 1.0 and d.report.ok, d.report.summary()
    assert d.report.n_converged == d.report.n_states == 16


def test_a_prior_that_does_not_stabilize_is_refused_with_the_numbers():
    from tests import byo_system

    # a crude model 10x too heavy and long: the gain is far too weak for the true pendulum
    env = byo_system.TorquePendulum()
    with pytest.raises(ValueError, match="does NOT stabilize the true simulator"):
        from_sim.lqr_from_sim(env, {"model_error": -0.9, "control_weight": 1e4,
                                     "check_states": 8})
    # ... and accepted when asked for
    prior = from_sim.lqr_from_sim(env, {"model_error": -0.9, "control_weight": 1e4,
                                         "check_states": 8, "require_stable": False})
    assert prior(jnp.zeros(2)).shape == (1,)
    with pytest.raises(ValueError, match=r"unknown option\(s\) \['gain'\]"):
        from_sim.lqr_from_sim(env, {"gain": 1.0})


def test_the_equilibrium_root_find_and_a_given_equilibrium():
    from tests import byo_system

    env = byo_system.TorquePendulum()
    # a constant torque moves the equilibrium: sin(theta*) = -u / (m g l)
    x, res = from_sim.find_equilibrium(env, np.array([0.2, 0.0]), np.array([1.0]))
    np.testing.assert_allclose(x, [math.asin(-1.0 / 9.8), 0.0], atol=1e-5)
    assert res <= from_sim.ROOT_TOL
    d = from_sim.synthesize(env, "lqr", model_error=0.0, check_states=8,
                             equilibrium={"state": [0.0, 0.0], "action": [0.0]})
    np.testing.assert_allclose(d.x_eq, 0.0)
    with pytest.raises(ValueError, match=r"equilibrium\.state: expected 2 finite numbers"):
        from_sim.synthesize(env, "lqr", equilibrium={"state": [0.0]})


def test_the_registry_entry_is_where_built_in_priors_are_found():
    for name in ("cartpole", "car_following", "racecar"):
        kinds = envs_jax.prior_kinds(name)
        assert kinds[-2:] == list(envs_jax.GENERIC_PRIORS)
        for kind in kinds:
            assert callable(envs_jax.prior_factory(name, kind))
    assert jax.tree.leaves(extend.make_prior("cartpole", envs_jax.make("cartpole"), "lqr", {}))


def test_the_built_in_factories_build_priors_of_the_priors_package():
    from corerl_jax import priors

    for name, own in (("cartpole", ["hinf", "lqr"]), ("car_following", ["bang_bang", "pd"]),
                      ("racecar", ["pid"])):
        assert envs_jax.prior_kinds(name)[:len(own)] == own
        for kind in own:
            prior = envs_jax.prior_factory(name, kind)(None, {})  # these ignore the env
            assert isinstance(prior, priors.Prior)
            assert type(prior).__module__.startswith("corerl_jax.priors.")
        with pytest.raises(ValueError, match=re.escape(f"expected one of {own} for env")):
            envs_jax.check_prior_kind(name, "mpc")
    with pytest.raises(AttributeError, match=re.escape("corerl_jax.priors.cartpole")):
        priors.cartpole_prior  # noqa: B018  (the flat module's name: says where it went)


@pytest.mark.parametrize("shape", [(), (1,), (3,), (2, 3)])
def test_computed_once_and_normal_once_change_no_bit(shape):
    from envs_jax.base import computed_once, normal_once

    x = jax.random.normal(jax.random.PRNGKey(1), shape) * jnp.float32(1e3)
    np.testing.assert_array_equal(computed_once(x), x)
    keys = jax.random.split(jax.random.PRNGKey(2), 16)
    # under vmap (as in a sweep), jitted: the same bits as jax.random.normal
    ours = jax.jit(jax.vmap(lambda k: normal_once(k, shape)))(keys)
    theirs = jax.jit(jax.vmap(lambda k: jax.random.normal(k, shape)))(keys)
    np.testing.assert_array_equal(ours, theirs)
    np.testing.assert_array_equal(jax.jit(jax.vmap(computed_once))(ours), ours)
    assert ours.shape == (16, *shape) and float(jnp.std(ours)) > 0.5

