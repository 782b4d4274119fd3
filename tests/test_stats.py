"""corerl_jax.outputs.stats: the bootstrap estimators against SciPy, analytic results and the
per-cell summary against the per-variant one (they share the per-seed reduction; the
all-episode std is pooled from moments in one and computed directly in the other)."""

from __future__ import annotations

import csv

import numpy as np
import pytest
import scipy.stats

from corerl_jax.outputs import results, stats


def test_iqm_is_scipy_trim_mean():
    rng = np.random.default_rng(0)
    for n in (1, 2, 3, 4, 5, 6, 7, 10, 13):
        x = rng.normal(size=n)
        assert stats.iqm(x) == pytest.approx(scipy.stats.trim_mean(x, 0.25), abs=1e-12)
    # vectorized over a leading (resample) axis
    x = rng.normal(size=(4, 8))
    np.testing.assert_allclose(stats.iqm(x), [scipy.stats.trim_mean(r, 0.25) for r in x])
    # robust: one wild seed out of 8 does not move it
    assert stats.iqm(np.r_[np.zeros(7), 1e6]) == 0.0


def test_probability_of_improvement_is_mann_whitney_u():
    rng = np.random.default_rng(1)
    x = rng.integers(0, 5, size=7).astype(float)  # integers: ties happen
    y = rng.integers(0, 5, size=5).astype(float)
    u = scipy.stats.mannwhitneyu(x, y).statistic
    assert stats.probability_of_improvement(x, y) == pytest.approx(u / (7 * 5))
    assert stats.probability_of_improvement(x, x) == pytest.approx(0.5)
    assert stats.paired_poi(np.c_[x[:5] + 100, y]) == 1.0


def test_pooled_std_is_the_std_of_all_episodes():
    rng = np.random.default_rng(2)
    runs = [rng.normal(i, 1 + i, size=n) for i, n in enumerate((5, 9, 1, 30))]
    m = np.stack([stats.run_moments(r) for r in runs])
    assert stats.pooled_std(m) == pytest.approx(np.std(np.concatenate(runs)), rel=1e-12)


def test_bootstrap_of_the_mean_matches_the_analytic_variance():
    # The bootstrap distribution of the mean has mean x̄ and variance var(x, ddof=0)/n.
    x = np.array([3.0, -1.0, 4.0, 1.5, 9.0, 2.0])
    boots = stats.stratified_bootstrap([x], lambda s: stats.mean(s[0]), n_boot=40_000)
    assert np.mean(boots) == pytest.approx(np.mean(x), abs=0.03)
    assert np.var(boots) == pytest.approx(np.var(x) / x.size, rel=0.03)


def test_interval_matches_scipy_percentile_bootstrap():
    x = np.random.default_rng(3).normal(10, 2, size=6)
    point, low, high = stats.interval([x], lambda s: stats.mean(s[0]), n_boot=20_000)
    ref = scipy.stats.bootstrap((x,), np.mean, method="percentile", n_resamples=20_000,
                                random_state=np.random.default_rng(7)).confidence_interval
    width = ref.high - ref.low
    assert point == pytest.approx(np.mean(x))
    assert low == pytest.approx(ref.low, abs=0.05 * width)
    assert high == pytest.approx(ref.high, abs=0.05 * width)
    assert low < point < high


def test_stratified_resampling_stays_within_each_stratum():
    # stratum sizes are kept: the mean of the concatenation is always 4/6
    strata = [np.zeros(2), np.ones(4)]
    boots = stats.stratified_bootstrap(
        strata, lambda s: np.mean(np.concatenate(s, axis=-1), axis=-1), n_boot=500)
    np.testing.assert_allclose(boots, 4 / 6)


def test_deterministic():
    x = np.random.default_rng(4).normal(size=6)
    f = lambda s: stats.iqm(s[0])  # noqa: E731
    assert stats.interval([x], f) == stats.interval([x], f)
    g = lambda s: stats.mean(s[0])  # noqa: E731
    assert stats.interval([x], g, seed=1)[1:] != stats.interval([x], g)[1:]


def _table(axes: dict[str, list[float]] | None = None, seeds: int = 6, episodes: int = 20):
    """A synthetic results table: lam=0 ~ the prior, lam=4 better by 5, adaptive by 9."""
    rng = np.random.default_rng(5)
    names = [*list(results.REQUIRED_COLUMNS), "diverged", *list(axes or {})]
    cols: dict[str, list] = {k: [] for k in names}
    points = [dict(zip(axes, p, strict=True)) for p in zip(*axes.values(), strict=True)] \
        if axes else [{}]
    for k_point, point in enumerate(points):
        for _v, (label, mode, lam, lam_max, gain) in enumerate(
                [("lam=0", "fixed", 0.0, np.nan, 0.0), ("lam=4", "fixed", 4.0, np.nan, 5.0),
                 ("adaptive", "adaptive", np.nan, 15.0, 9.0)]):
            for s in range(seeds):
                for e in range(episodes):
                    prior = -100 + rng.normal()
                    ret = prior + gain * (1 - k_point) + 3 * rng.normal()
                    row = dict(algo="ddpg", env="cartpole", variant=label, lam_mode=mode,
                               lam=lam, lam_max=lam_max, seed=s, episode=e,
                               episode_return=ret, prior_return=prior, improvement=ret - prior,
                               lam_mean=1.0, eval_return=np.nan, diverged=0.0, **point)
                    for k in names:
                        cols[k].append(row[k])
    return cols


def test_cell_summary_agrees_with_the_variant_summary():
    cols = _table()
    recs = stats.cell_summary(cols)
    ref = stats.summarize(cols)
    assert [r["variant"] for r in recs] == [r["variant"] for r in ref]
    for r, q in zip(recs, ref, strict=True):
        assert r["final_mean"] == pytest.approx(q["final_mean_improvement"], rel=1e-12)
        assert r["all_episode_std"] == pytest.approx(q["all_episode_std"], rel=1e-12)
        for name in ("final_mean", "final_iqm", "all_episode_std"):
            assert r[f"{name}_low"] <= r[name] <= r[f"{name}_high"]
        assert r["n_seeds"] == 6
    lam0, lam4, ad = recs
    assert lam0["poi_vs_lam0"] == 0.5
    assert lam4["poi_vs_lam0"] > 0.9 and ad["poi_vs_lam0"] > 0.9
    assert lam4["final_mean_low"] > 0 and lam0["final_mean_low"] < 0 < lam0["final_mean_high"]
    rec = stats.recommend(recs)
    assert [(r["variant"], r["lam"]) for r in rec] == [("lam=4", 4.0)]
    assert rec[0]["adaptive"] == {"adaptive": ad["final_mean_low"]}
    text = stats.format_table(recs)
    assert "recommended λ: 4.00" in text and "adaptive" in text


def test_cells_group_by_axis_values_and_divergence_is_per_run():
    cols = _table({"ddpg.actor_lr": [1e-4, 1e-3]})
    n = len(cols["variant"])
    # seed 0 of lam=4 diverges at the second axis value only
    for i in range(n):
        if cols["ddpg.actor_lr"][i] == 1e-3 and cols["variant"][i] == "lam=4" \
                and cols["seed"][i] == 0:
            cols["diverged"][i] = 1.0
    recs = stats.cell_summary(cols)
    assert [(r["ddpg.actor_lr"], r["variant"]) for r in recs] == [
        (1e-4, "lam=0"), (1e-4, "lam=4"), (1e-4, "adaptive"),
        (1e-3, "lam=0"), (1e-3, "lam=4"), (1e-3, "adaptive")]
    assert [r["n_seeds"] for r in recs] == [6, 6, 6, 6, 5, 6]
    # the first point has gains 5 and 9, the second none: the groups are not mixed
    assert recs[1]["final_mean_low"] > 2 and abs(recs[4]["final_mean"]) < 2
    assert len(stats.recommend(recs)) == 2
    assert "ddpg.actor_lr" in stats.format_table(recs).splitlines()[0]


def test_summary_csv_round_trip(tmp_path):
    recs = stats.cell_summary(_table({"ddpg.lam_max": [5.0, 15.0]}, seeds=3, episodes=5))
    path = stats.write_summary(tmp_path / stats.SUMMARY_FILENAME, recs)
    with open(path, newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 6
    assert list(rows[0])[:2] == ["ddpg.lam_max", "variant"]
    for row, rec in zip(rows, recs, strict=True):
        assert float(row["final_iqm_low"]) == rec["final_iqm_low"]
        assert int(row["n_seeds"]) == 3
        assert (row["lam"] == "") == (rec["lam_mode"] == "adaptive")


def test_markdown_table_has_one_row_per_cell_with_intervals():
    recs = stats.cell_summary(_table({"ddpg.tau": [0.01, 0.1]}, seeds=3, episodes=5))
    lines = stats.markdown_table(recs).splitlines()
    assert len(lines) == 2 + 6 and lines[0].startswith("| ddpg.tau | variant |")
    assert all(line.count("|") == lines[0].count("|") for line in lines)
    assert results.format_number(recs[1]["final_mean_low"]) in lines[3]
