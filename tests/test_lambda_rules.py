"""The λ rules (corerl_jax.mixing.rules): the registry, the scaled rule's invariance to the
reward's scale, the certified rule's floor, and rules as variants of one program."""

from __future__ import annotations

import csv
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from corerl_jax import config as config_lib
from corerl_jax import grid as grid_lib
from corerl_jax.fields import ConfigError
from corerl_jax.mixing import LambdaState, Mixing, RuleSet, init_lambda_state, step_lambda
from corerl_jax.mixing import rules as rules_lib
from corerl_jax.mixing.rules import scaled

TINY = "tests/configs/tiny.yaml"


def _trajectory(rule_name, tds, section=None, **mixing):
    """λ of the rule alone over ``tds`` (episode past the warm-up, t > 0)."""
    rule, c = rules_lib.build_constants(rule_name, {rule_name: section or {}})
    hp = Mixing(adaptive=True, warmup_episodes=0, **mixing).replace(
        rules=RuleSet(rules=(rule,), constants=(c,)))
    state = init_lambda_state(hp)

    def step(state, td):
        lam, _, state = step_lambda(hp, state, td, 1, 10)
        return state, lam

    return np.asarray(jax.lax.scan(step, state, jnp.asarray(tds, jnp.float32))[1])


def test_the_scaled_rule_gives_the_same_lambdas_at_every_reward_scale():
    rng = np.random.default_rng(0)
    for _ in range(3):  # synthetic TD sequences: heavy-tailed, drifting
        tds = rng.standard_t(3, 400) * np.exp(np.linspace(0, 2, 400))
        ref = _trajectory("scaled", tds)
        assert 0.5 < ref.mean() < 14.5
        for k in (0.1, 10.0):
            np.testing.assert_allclose(_trajectory("scaled", k * tds), ref, rtol=2e-5, atol=1e-5)
        paper = [_trajectory("paper", k * tds).mean() for k in (0.1, 1.0, 10.0)]
        assert paper[2] > 1.1 * paper[1] > 1.21 * paper[0]  # the paper's rule is not


def test_the_scaled_rules_scale_starts_at_the_first_td_error_and_is_floored():
    c = scaled.constants({})
    s0 = scaled.init(c)
    assert float(scaled.scale(s0, c)) == pytest.approx(c.sigma_floor)  # defined before any δ
    lam, s1 = scaled.update(s0, jnp.float32(-3.0), c, Mixing())
    assert float(scaled.scale(s1, c)) == pytest.approx(3.0)  # bias-corrected: |δ_first|
    assert float(lam) == pytest.approx(15.0 * (1 - np.exp(-c.C)), rel=1e-6)
    lam0, _ = scaled.update(s0, jnp.float32(0.0), c, Mixing())
    assert float(lam0) == 0.0  # all |δ| = 0 so far: the floor keeps it defined


def test_the_rules_state_moves_only_on_steps_with_a_previous_one():
    rule, c = rules_lib.build_constants("scaled", {})
    hp = Mixing(adaptive=True).replace(rules=RuleSet(rules=(rule,), constants=(c,)))
    state = init_lambda_state(hp)
    for t, valid in ((0, True), (3, False)):
        _, _, new = step_lambda(hp, state, jnp.float32(2.0), t, 0, valid)
        assert float(new.rules[0].w) == 0.0
    _, _, new = step_lambda(hp, state, jnp.float32(2.0), 3, 0, True)
    assert float(new.rules[0].w) > 0.0


def test_the_certified_rule_never_mixes_below_its_floor():
    rule, c = rules_lib.build_constants("certified", {"certified": {"floor": 6.0}})
    hp = Mixing(adaptive=True, lam_warmup=2.0, warmup_episodes=5).replace(
        rules=RuleSet(rules=(rule,), constants=(c,)))
    state = init_lambda_state(hp)
    for td, t, episode in ((0.0, 3, 10), (100.0, 3, 10), (1.0, 0, 1), (1.0, 4, 1)):
        lam, _, _ = step_lambda(hp, state, jnp.float32(td), t, episode)
        assert float(lam) >= 6.0  # warm-up included
    lam, _, _ = step_lambda(hp, state, jnp.float32(100.0), 3, 10)
    assert float(lam) == pytest.approx(15.0, rel=1e-5)  # the base (paper) rule above it


def test_rules_are_named_or_imported_and_refused_in_one_line():
    assert {"paper", "scaled", "certified"} <= set(rules_lib.names())
    assert rules_lib.get("corerl_jax.mixing.rules.scaled:RULE") is scaled.RULE
    with pytest.raises(ConfigError, match="unknown rule 'nope'"):
        rules_lib.get("nope")
    with pytest.raises(ConfigError, match="cannot import the rule"):
        rules_lib.get("no_such_module:RULE")
    data = config_lib.load(TINY)
    with pytest.raises(ConfigError, match=r"mixing\.scaled\.decay"):
        config_lib.from_dict({**config_lib.to_dict(data), "mixing": {"scaled": {"decay": 1.0}}})
    with pytest.raises(ConfigError, match="certified rule needs one"):
        rules_lib.get("certified").prepare(rules_lib.build_constants("certified", {})[1],
                                           rules_lib.PrepareContext(data))


def test_sweep_rules_add_one_variant_each_and_adaptive_means_paper():
    cfg = config_lib.load(TINY)
    assert [v.name for v in grid_lib.variants(cfg)] == ["lam=0", "lam=4", "adaptive"]
    assert grid_lib.hparams(cfg, grid_lib.variants(cfg)).mixing.rules is None  # today's
    two = config_lib.validate(cfg.__class__(**{**cfg.__dict__, "sweep": cfg.sweep.__class__(
        **{**cfg.sweep.__dict__, "rules": ("paper", "scaled")})}))
    vs = grid_lib.variants(two)
    assert [v.name for v in vs] == ["lam=0", "lam=4", "adaptive", "adaptive_scaled"]
    rs = grid_lib.hparams(two, vs).mixing.rules
    s = two.sweep.seeds
    np.testing.assert_array_equal(rs.index, np.repeat([0, 0, 0, 1], s))
    assert rs.constants[1].C.shape == (4 * s,)


def test_a_rules_constant_is_a_grid_axis():
    cfg = config_lib.from_dict({**config_lib.to_dict(config_lib.load(TINY)),
                                "sweep": {**config_lib.to_dict(config_lib.load(TINY))["sweep"],
                                          "rules": ["scaled"],
                                          "axes": {"mixing.scaled.C": [0.5, 2.0]}}})
    assert "mixing.scaled.C" in config_lib.axis_keys("ddpg")
    vs = grid_lib.variants(cfg)
    rs = grid_lib.hparams(cfg, vs).mixing.rules
    assert rs.index is None  # one rule: no index
    np.testing.assert_array_equal(rs.constants[0].C, np.repeat([0.5, 2.0], len(vs) * 2))
    with pytest.raises(ConfigError, match=r"mixing\.scaled\.decay"):
        config_lib.from_dict({**config_lib.to_dict(cfg), "sweep": {
            **config_lib.to_dict(cfg)["sweep"], "axes": {"mixing.scaled.decay": [1.5]}}})


@pytest.mark.parametrize("config", [TINY, "tests/configs/tiny_ppo.yaml"])
def test_two_rules_run_as_two_variants_of_one_program(config, tmp_path):
    import corerl_jax

    lines = []
    corerl_jax.run(config, out=tmp_path / "out", rules="paper,scaled", figures=False,
                   progress=False, print_fn=lines.append)
    with open(tmp_path / "out" / "summary.csv") as f:
        rows = {r["variant"]: r for r in csv.DictReader(f)}
    assert {"adaptive", "adaptive_scaled"} <= set(rows)
    assert rows["adaptive_scaled"]["lam_mode"] == "adaptive"
    assert sum("compile 2/2: the chunk program" in x for x in lines) == 1  # one program
    assert LambdaState  # the one pytree the learners carry


@pytest.mark.slow
def test_the_scaled_rules_mean_lambda_ignores_the_rewards_scale_end_to_end(tmp_path):
    """The issue's check: cartpole DDPG, 2 seeds, episodes 5-29, the same constants at a
    reward x1 and x10: the scaled rule's mean λ within 10 %, the paper's further apart
    (measured: paper 9.21 -> 13.79, scaled 3.29 -> 3.38)."""
    import yaml

    import corerl_jax
    import tests.reward_scaled as scaled_envs

    means = {}
    for k in (1.0, 10.0):
        data = yaml.safe_load(Path("configs/cartpole_ddpg_cpu.yaml").read_text())
        data["env"]["name"] = scaled_envs.name(k)
        data["mixing"]["warmup_episodes"] = 5
        path = tmp_path / f"x{k:g}.yaml"
        path.write_text(yaml.safe_dump(data))
        out = tmp_path / f"out{k:g}"
        corerl_jax.run(path, out=out, seeds=2, lams=[0.0], rules="paper,scaled", episodes=30,
                       chunk_episodes=30, figures=False, progress=False, print_fn=lambda s: None)
        with open(out / "results.csv") as f:
            rows = [r for r in csv.DictReader(f) if 5 <= int(r["episode"]) <= 29]
        for v in ("adaptive", "adaptive_scaled"):
            means[v, k] = np.mean([float(r["lam_mean"]) for r in rows if r["variant"] == v])
    rel = {v: abs(means[v, 10.0] - means[v, 1.0]) / means[v, 1.0]
           for v in ("adaptive", "adaptive_scaled")}
    assert rel["adaptive_scaled"] <= 0.10 < rel["adaptive"], (means, rel)
