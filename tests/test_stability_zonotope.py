"""The per-cell invariant sets (corerl_jax.stability.zonotope) and their adversary."""

from __future__ import annotations

import dataclasses
import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from corerl_jax import stability as st
from corerl_jax.stability import adversary as adv
from corerl_jax.stability import zonotope as zn

U_MAX, TAU, ME = 10.0, 0.02, 0.6


@pytest.fixture(scope="module")
def K():  # noqa: N802 (the gain's symbol)
    return np.ravel(st.cartpole_design().K)


@pytest.fixture(scope="module")
def cert4(K):
    return zn.certify_cells(4.0, K, u_max=U_MAX, tau=TAU, model_error=ME)


def test_lam4_is_certified_below_the_initial_box_and_shrinks_with_lam(cert4, K):
    assert cert4.certified and len(cert4.cells) == zn.DEFAULT_CELLS
    assert 0 < cert4.theta_bound < 0.5
    c8 = zn.certify_cells(8.0, K, u_max=U_MAX, tau=TAU, model_error=ME)
    assert c8.certified and c8.theta_bound < 0.6 * cert4.theta_bound
    # the cells cover the family without gaps, and every margin is below 1
    edges = [c.plants for c in cert4.cells]
    assert edges[0][0] == 0.0 and edges[-1][1] == 1.0
    assert all(a[1] == b[0] for a, b in itertools.pairwise(edges))
    assert all((c.margins <= 1.0).all() for c in cert4.cells)


def test_infeasible_cases(K):
    c0 = zn.certify_cells(0.0, K, u_max=U_MAX, tau=TAU, model_error=ME)
    assert not c0.certified and "unstable" in c0.reason and c0.theta_bound is None
    c1 = zn.certify_cells(1.0, K, u_max=U_MAX, tau=TAU, model_error=ME)
    assert not c1.certified and "diverge" in c1.reason and c1.sets_json() is None
    with pytest.raises(ValueError, match="plants"):
        zn.certify_cells(4.0, K, u_max=U_MAX, tau=TAU, model_error=ME, plants="box")


def test_zonotope_geometry(cert4):
    """Support, support points, gauge and the 2-D outline agree with brute force."""
    cs = cert4.cells[0]
    G = cs.generators
    rng = np.random.default_rng(0)
    pts = rng.uniform(-1, 1, size=(2000, len(G))) @ G  # random points of S
    for d in rng.normal(size=(5, 4)):
        assert (pts @ d <= cs.support(d) + 1e-12).all()
        b = cs.boundary_point(d)
        assert b @ d == pytest.approx(cs.support(d), rel=1e-12)
        lo, hi = cs.gauge_bounds(b)
        assert lo <= 1.0 + 1e-9 and hi >= 1.0 - 1e-9 and hi - lo < 1e-5
        assert cs.gauge(0.5 * b) == pytest.approx(0.5, rel=1e-5)
        assert cs.gauge_bounds(1.01 * b)[0] > 1.0  # just outside: proven outside
    assert cs.bounds[2] == pytest.approx(cs.support(np.eye(4)[2]), rel=1e-12)
    poly = cs.polygon([2, 3])
    assert poly[0].max() == pytest.approx(cs.bounds[2], rel=1e-3)
    assert poly[1].max() == pytest.approx(cs.bounds[3], rel=1e-3)


def test_one_step_invariance_on_the_nonlinear_plant(cert4, K):
    """Independent of the construction: states of S_j (the true plant's cell, the largest
    bound), under the nonlinear step of the cell's two end plants with bang-bang and
    random learner actions, land inside S_j again (exact gauge)."""
    cs = cert4.cells[0]
    rng = np.random.default_rng(1)
    starts = np.vstack([cs.boundary_point(np.eye(4)[2]), cs.boundary_point(K),
                        cs.boundary_point(rng.normal(size=(5, 4))),
                        0.7 * cs.boundary_point(rng.normal(size=(1, 4)))])
    plants = adv.family_params(cs.plants, ME)
    us = np.array([-U_MAX, U_MAX, rng.uniform(-U_MAX, U_MAX)])
    with jax.enable_x64(True):
        stack = jax.tree.map(lambda *v: jnp.asarray(v, jnp.float64), *plants)
        step = jax.vmap(jax.vmap(jax.vmap(
            lambda p, s, u: adv.mixed_step(p, jnp.asarray(K), U_MAX, cert4.lam, s, u),
            (None, None, 0)), (None, 0, None)), (0, None, None))
        nxt = np.asarray(step(stack, jnp.asarray(starts), jnp.asarray(us))).reshape(-1, 4)
    worst = max(cs.gauge_bounds(s)[1] for s in nxt)
    assert worst <= 1.0, worst
    assert worst > 0.99  # a boundary start under the worst action nearly stays on it


def test_adversary_cannot_break_the_sets_and_the_bound_is_tight(cert4, K):
    rep = adv.attack_cells(cert4, K, U_MAX, 4.0, ME, n_starts=12, iters=20,
                           reach_horizon=600, iters_switch=10)
    assert rep["gauge_max"] <= 1.0 and rep["gauge_lower_max"] <= 1.0
    assert rep["theta_max"] <= cert4.theta_bound * (1 + 1e-9)
    # the target: within 3x of what the adversary reaches on a fixed plant
    assert 0 < rep["theta_reachable"] <= cert4.theta_bound <= 3 * rep["theta_reachable"]


def test_adversary_breaks_a_set_too_small(cert4, K):
    """Half the set is not invariant: the adversary proves states leave it."""
    small = [dataclasses.replace(c, W_gens=0.5 * c.W_gens, bounds=0.5 * c.bounds)
             for c in cert4.cells]
    wrong = dataclasses.replace(cert4, cells=tuple(small))
    rep = adv.attack_cells(wrong, K, U_MAX, 4.0, ME, cells=(0,), n_starts=8, iters=10,
                           reach_horizon=50, iters_switch=5)
    assert rep["gauge_lower_max"] > 1.0
