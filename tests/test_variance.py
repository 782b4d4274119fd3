import numpy as np
import pytest

from corerl_jax.outputs import variance


def _probes(lams, seeds=8, episodes=20, n_probe=5, seed=0):
    """Mixed actions built exactly as the learner does, from RL actions that spread
    equally for every lambda: the measured ratio must then be (1/(1+lam))^2."""
    rng = np.random.default_rng(seed)
    mu = rng.normal(0.0, 2.0, size=(1, seeds, episodes, n_probe, 1))  # same for every lam
    u_prior = rng.normal(0.0, 1.0, size=(1, 1, 1, n_probe, 1))
    lam = np.asarray(lams, float)
    w = 1.0 / (1.0 + np.nan_to_num(lam, nan=5.0))[:, None, None, None, None]
    u = w * mu + (1 - w) * u_prior
    return {"probe_u_mix": u, "lam": lam}


def test_ratio_equals_theorem_1_when_rl_policies_spread_equally(tmp_path):
    probes = _probes([0, 1, 4, 16, np.nan])  # nan: the adaptive variant, ignored
    table = variance.scaling_table(probes, n_points=3)
    assert table["lams"] == [0, 1, 4, 16] and table["episodes"] == [6, 12, 19]
    for ratio, pred in zip(table["ratio"], table["predicted"], strict=True):
        np.testing.assert_allclose(ratio, pred, rtol=1e-10)
    assert variance.plot_variance_scaling(table, tmp_path / "v.png").stat().st_size > 10_000


def test_variance_is_across_seeds_not_across_probe_states():
    probes = _probes([0, 1])
    # shift every seed's actions by the same amount at each probe state: no change
    shifted = dict(probes, probe_u_mix=probes["probe_u_mix"] + np.arange(5)[:, None] * 100)
    a = variance.variance_across_seeds(probes["probe_u_mix"], [3])
    b = variance.variance_across_seeds(shifted["probe_u_mix"], [3])
    np.testing.assert_allclose(a, b, rtol=1e-8)


def test_needs_lambda_zero_and_the_file(tmp_path):
    with pytest.raises(ValueError, match="lambda = 0"):
        variance.scaling_table(_probes([1, 2]))
    with pytest.raises(FileNotFoundError, match=r"probes\.npz"):
        variance.load_probes(tmp_path)
