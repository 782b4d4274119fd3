"""The robust certificate of a config (``--config``) with a prior that saturates below the
motor: the cartpole's H-infinity gain clipped at +-2 N on a cartpole whose force bound is
+-5 N (tests/narrow_prior.py). The learner acts within the env's +-5 N, as the sweep's
learners do, so the certificate and its adversary must give it that authority."""

from __future__ import annotations

import dataclasses
import json
import os
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs_jax
from corerl_jax.priors import feedback as fb_lib
from corerl_jax.stability import cells as cells_lib
from corerl_jax.stability import cli
from corerl_jax.stability import sim_adversary as sa
from corerl_jax.stability import system as sys_lib
from tests.narrow_prior import narrow_hinf

ROOT = Path(__file__).resolve().parents[1]
FORCE, PRIOR_MAX = 5.0, 2.0
CONFIG = f"""algo: ddpg
env:
  name: cartpole
  params: {{force_mag: {FORCE}}}
prior:
  kind: tests.narrow_prior:narrow_hinf
  options: {{u_max: {PRIOR_MAX}}}
"""


@pytest.fixture(scope="module")
def narrow():
    env = envs_jax.make("cartpole", force_mag=FORCE)
    prior = narrow_hinf(env, {"u_max": PRIOR_MAX})
    return env, prior, sys_lib.sim_system(env, fb_lib.linear_feedback(prior))


@pytest.fixture(scope="module")
def certs(narrow):
    return {lam: cells_lib.certify_system(narrow[2], lam) for lam in (2.0, 4.0)}


@pytest.fixture()
def config(tmp_path):
    path = tmp_path / "narrow.yaml"
    path.write_text(CONFIG)
    return path


def test_the_learner_has_the_env_bounds_not_the_prior_saturation(narrow):
    _, _, system = narrow
    np.testing.assert_array_equal(system.learner_low, [-FORCE])
    np.testing.assert_array_equal(system.learner_high, [FORCE])
    np.testing.assert_array_equal(system.feedback.high, [PRIOR_MAX])  # the prior's own law
    np.testing.assert_allclose(cells_lib.learner_share(system, 4.0), [FORCE / 5.0])
    low, high, corners = sa._bounds(system)  # the adversary's action box
    assert float(low[0]) == -FORCE and float(high[0]) == FORCE
    np.testing.assert_array_equal(np.sort(np.ravel(corners)), [-FORCE, FORCE])


def test_lam_2_is_refused_in_one_line_and_the_arm_does_fall(narrow, certs):
    env, prior, _ = narrow
    c = certs[2.0]
    assert not c.certified
    assert "overpower" in c.reason and "\n" not in c.reason
    assert "[-5, 5]" in c.reason and "[-2, 2]" in c.reason
    assert certs[4.0].certified  # 4/5 of the prior's 2 N outweighs the learner's 5/5 N

    # why: a learner pushing at +5 N drops the pole at lambda = 2 (the prior's 2/3 x 2 N
    # cannot cancel the learner's 1/3 x 5 N)
    def step(x, _):
        a = jnp.clip((FORCE + 2.0 * prior(env.observe(x))) / 3.0, -FORCE, FORCE)
        nxt = env.next_state(x, a)
        return nxt, nxt

    _, xs = jax.lax.scan(step, jnp.zeros(4), None, length=100)
    assert np.abs(np.asarray(xs)[:, 2]).max() > 0.5  # rad: fallen


def _learners(rng, n, horizon):
    """``[4 n, T]`` learner sequences within +-FORCE: bang-bang switching every step, held
    for random stretches, uniform, and a constant push at either bound."""
    iid = FORCE * rng.choice([-1.0, 1.0], (n, horizon))
    flips = rng.uniform(size=(n, horizon)) < 0.05
    held = FORCE * np.where(np.cumsum(flips, axis=1) % 2 == 0, 1.0, -1.0)
    held *= rng.choice([-1.0, 1.0], (n, 1))
    uniform = rng.uniform(-FORCE, FORCE, (n, horizon))
    const = FORCE * np.repeat(rng.choice([-1.0, 1.0], (n, 1)), horizon, axis=1)
    return np.vstack([iid, held, uniform, const])


def _monte_carlo(env, prior, lam, cell, x_eq, horizon=300, seed=0):
    """Every state of the true plant under the executed mix, from starts on and inside the
    cell's set, for the learners of :func:`_learners`: ``[N, T + 1, n]``."""
    rng = np.random.default_rng(seed)
    n = x_eq.size
    d = rng.normal(size=(64, n))
    starts = cell.boundary_point(d) * (1.0 - 1e-6)
    starts = np.vstack([starts, starts * rng.uniform(0.0, 1.0, (64, 1))])
    u = _learners(rng, len(starts) // 4 + 1, horizon)[: len(starts)]

    @jax.jit
    def run(x0, u_seq):
        def step(x, u_rl):
            a = jnp.clip((u_rl + lam * prior(env.observe(x))) / (1.0 + lam), -FORCE, FORCE)
            nxt = env.next_state(x, a)
            return nxt, nxt

        return jax.vmap(lambda x, us: jax.lax.scan(step, x, us)[1])(x0, u_seq)

    xs = run(jnp.asarray(x_eq + starts, jnp.float32), jnp.asarray(u, jnp.float32))
    return np.concatenate([x_eq + starts[:, None], np.asarray(xs, np.float64)], axis=1)


def _support_ratio(cell, dx, seed=0):
    """``max_d d'dx / h_S(d)`` per state over 2 048 directions (a lower bound on the gauge:
    > 1 is a proven exit) ``[N]``."""
    n = dx.shape[-1]
    D = np.vstack([np.eye(n), -np.eye(n), np.random.default_rng(seed).normal(size=(2048, n))])
    D /= np.asarray(cell.bounds)[None]  # the set's axes differ by 100x
    h = np.abs(D @ cell.generators.T).sum(-1)
    return (dx @ (D / h[:, None]).T).max(axis=1)


def test_monte_carlo_learner_at_the_env_bounds_stays_in_the_certified_set(narrow, certs):
    env, prior, system = narrow
    lam, cert, tol = 4.0, certs[4.0], 1e-3  # float32 steps: 0.1 % tolerance
    cell = cert.cell_of(0.0)  # the true simulator's
    xs = _monte_carlo(env, prior, lam, cell, system.x_eq)
    dx = (xs - system.x_eq).reshape(-1, system.n)
    ratio = _support_ratio(cell, dx)
    assert ratio.max() <= 1.0 + tol, f"{(ratio > 1 + tol).sum()} states left the set"
    for i in np.argsort(ratio)[::-1][:4]:  # the exact gauge of the outermost states
        assert cell.gauge_bounds(dx[i], tol=1e-4)[1] <= 1.0 + tol
    late = np.abs(xs[:, 100:] - system.x_eq).max(axis=(0, 1))
    assert (late > 0.7 * np.asarray(cert.state_bound)).all()  # the learners use the set

    # the old assumption (the learner within the prior's +-2 N) certifies a smaller set,
    # which the same learners at +-5 N leave: the check tells the two apart
    weak = dataclasses.replace(system, learner_low=np.array([-PRIOR_MAX]),
                               learner_high=np.array([PRIOR_MAX]))
    old = cells_lib.certify_system(weak, lam)
    assert old.certified and old.state_bound[2] < 0.5 * cert.state_bound[2]
    old_cell = old.cell_of(0.0)
    xs_old = _monte_carlo(env, prior, lam, old_cell, system.x_eq)
    assert _support_ratio(old_cell, (xs_old - system.x_eq).reshape(-1, system.n)).max() > 1.5


def test_config_without_method_names_learner_and_prior_bounds(config, capsys):
    res = cli.main(["--config", str(config), "--lams", "2,4", "--no-adversary", "--json"])
    out = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert out == json.loads(json.dumps(res))
    assert out["learner_low"] == [-FORCE] and out["learner_high"] == [FORCE]
    assert out["prior_low"] == [-PRIOR_MAX] and out["prior_high"] == [PRIOR_MAX]
    assert "action_low" not in out and "action_high" not in out
    assert out["certified"] == [False, True]
    assert "overpower" in out["per_lam"][0]["reason"]


def test_config_with_method_paper_is_one_line_exit_2(config, capsys):
    with pytest.raises(SystemExit) as e:
        cli.main(["--config", str(config), "--method", "paper"])
    assert e.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "robust method only" in err[0] and "--method" in err[0]


def test_importing_the_stability_package_imports_no_jax():
    code = "import sys, corerl_jax.stability; print('jax' in sys.modules)"
    env = {k: v for k, v in os.environ.items() if k != "TF_CPP_MIN_LOG_LEVEL"}
    p = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True,
                       text=True, timeout=120, check=True)
    assert p.stdout.split()[-1] == "False"


@pytest.mark.cli
def test_cli_config_prints_no_xla_log_on_a_warm_cache(config):
    # as a user's shell: no log level inherited from this process's jax; the session's XLA
    # cache is filled by the first run, and the second loads every program from it
    env = {k: v for k, v in os.environ.items() if k != "TF_CPP_MIN_LOG_LEVEL"}
    cmd = [sys.executable, "-m", "corerl_jax.stability", "--config", str(config), "--lams",
           "2,4", "--json"]
    for _ in range(2):
        p = subprocess.run(cmd, cwd=ROOT, env=env, capture_output=True, text=True,
                           timeout=900)
        assert p.returncode == 0, p.stderr[-2000:]
    lines = [ln for ln in p.stderr.splitlines() if "warp" not in ln]
    assert lines == [], lines[:3]
    res = json.loads(p.stdout.strip().splitlines()[-1])
    per = {q["lam"]: q for q in res["per_lam"]}
    assert not per[2.0]["certified"] and per[4.0]["certified"] and not per[4.0]["broken"]
    # the adversary at +-5 N reaches more than the old +-2 N certificate's 0.0082 rad
    assert per[4.0]["reach"][2] > 0.015
    assert all(r >= 1.0 for r in per[4.0]["bound_over_reach"])
