"""The certified rule's sets as data (corerl_jax.stability.floor.Region): the in-graph
membership test against the stability module's own check, and the two results.csv columns
that exist only when a certified variant is in the grid."""

from __future__ import annotations

import csv

import jax
import numpy as np
import pytest

from corerl_jax import config as config_lib
from corerl_jax.learners.episode import REGION_METRICS
from corerl_jax.stability import floor

TINY = "tests/configs/tiny.yaml"


def test_the_in_graph_test_agrees_with_the_stability_modules_check_on_sampled_states():
    """Sound (a state the polytope holds is in the zonotope) and nearly exact: the share of
    sampled states the two disagree on is small (only the thin band inside the boundary)."""
    from corerl_jax.stability.cells import certify_system
    from corerl_jax.stability.from_config import load_system

    cfg = config_lib.load(TINY)
    region = floor.certified_region(cfg, 4.0)
    _, _, sys_ = load_system(cfg)
    cs = certify_system(sys_, 4.0).cell_of(0.0)
    rng = np.random.default_rng(0)
    # points of the set's boundary in random directions, scaled by 0.5 ... 1.2
    d = rng.normal(size=(600, sys_.n)) / cs.bounds
    dev = rng.uniform(0.5, 1.2, size=(600, 1)) * cs.boundary_point(d)
    ours = np.asarray(jax.vmap(lambda x: floor.inside(region, x)[0])(region.x_eq + dev))
    exact = cs.contains_many(dev)
    assert 0.2 < exact.mean() < 0.9  # the sample straddles the boundary
    assert not np.any(ours & ~exact)  # sound
    assert np.mean(ours != exact) < 0.05, np.mean(ours != exact)
    in_safe = np.asarray(jax.vmap(lambda x: floor.inside(region, x)[1])(region.x_eq + dev))
    assert in_safe.all()  # the paper's cartpole: all of the state space is safe


def test_the_safe_box_narrows_the_safe_set():
    region = floor.certified_region(config_lib.load(TINY), 4.0, ((2, -0.05, 0.05),))
    x = np.zeros(4, np.float32)
    assert bool(floor.inside(region, x)[1])
    x[2] = 0.06
    assert not bool(floor.inside(region, x)[1])


@pytest.mark.parametrize("config", [TINY, "tests/configs/tiny_ppo.yaml"])
def test_the_set_shares_are_columns_only_with_a_certified_variant(config, tmp_path):
    import corerl_jax

    corerl_jax.run(config, out=tmp_path / "cert", rules="paper,certified", figures=False,
                   progress=False, print_fn=lambda *a: None)
    with open(tmp_path / "cert" / "results.csv") as f:
        rows = list(csv.DictReader(f))
    for name in REGION_METRICS:
        shares = np.array([float(r[name]) for r in rows if r[name]])  # empty: never entered
        assert len(shares) and np.all((shares >= 0) & (shares <= 1)), name
    cert = np.array([float(r["cert_set_frac"]) for r in rows])
    assert cert.max() > 0.5  # the cartpole starts near the equilibrium
    corerl_jax.run(config, out=tmp_path / "plain", rules="paper", figures=False,
                   progress=False, print_fn=lambda *a: None)
    with open(tmp_path / "plain" / "results.csv") as f:
        assert not set(REGION_METRICS) & set(csv.DictReader(f).fieldnames)


@pytest.mark.slow
def test_the_certified_rule_keeps_the_state_in_its_set_on_the_cartpole(tmp_path):
    """The issue's check (about 40 s on 2 cores): cartpole DDPG with the H∞ prior, the
    fixed λs and the certified rule, 3 seeds x 150 episodes. From the first step inside
    λ_floor's certified set, >= 99 % of the certified variant's steps stay inside (measured:
    all of them); episodes start outside it (θ0 up to 0.5 rad), so the share over all
    steps is lower and is reported, not asserted."""
    import corerl_jax

    corerl_jax.run("configs/cartpole_ddpg_cpu.yaml", out=tmp_path / "out", rules="certified",
                   seeds=3, episodes=150, figures=False, progress=False,
                   print_fn=lambda *a: None)
    with open(tmp_path / "out" / "results.csv") as f:
        rows = [r for r in csv.DictReader(f) if r["variant"] == "adaptive_certified"]
    kept = np.array([float(r["cert_kept_frac"]) for r in rows if r["cert_kept_frac"]])
    steps_in = np.array([float(r["cert_set_frac"]) for r in rows])
    assert len(kept) > 0.8 * len(rows)  # most episodes enter the set
    assert kept.mean() >= 0.99 and kept.min() >= 0.99, (kept.mean(), kept.min())
    assert steps_in.mean() > 0.4
