"""results.csv writer/reader/summary and the Fig. 3 plots, on synthetic sweep data."""

from __future__ import annotations

import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from corerl_jax.outputs import plot, results
from corerl_jax.outputs.results import REQUIRED_COLUMNS, read_csv, write_csv
from corerl_jax.outputs.stats import summarize, summary_markdown

REPO = Path(__file__).resolve().parents[1]

# Variants in a deliberately unsorted order (summaries must sort them).
VARIANTS = [("adaptive", "adaptive", math.nan, 15.0), ("lam=8", "fixed", 8.0, math.nan),
            ("lam=0", "fixed", 0.0, math.nan), ("lam=2", "fixed", 2.0, math.nan)]
N_SEEDS, N_EPISODES = 3, 40
EXTRA = ["max_abs_theta", "max_abs_x", "critic_loss"]


def _arrays():
    """Per-(variant, seed, episode) values as ``[V, S, E]`` arrays, built by formula."""
    rng = np.random.default_rng(1234)
    v, s, e = np.meshgrid(np.arange(len(VARIANTS)), np.arange(N_SEEDS),
                          np.arange(N_EPISODES), indexing="ij")
    base = np.array([40.0, 25.0, -300.0, 60.0])[v]
    improvement = base * (1 - np.exp(-e / 8.0)) + 7.0 * s + rng.normal(0, 3, v.shape) / 3
    prior = -200.0 + rng.normal(0, 1, v.shape) * (1 / 7)
    episode_return = prior + improvement
    eval_return = np.where(e % 10 == 9, episode_return + 0.5, np.nan)
    lam_fixed = np.array([np.nan, 8.0, 0.0, 2.0])[v]
    lam_mean = np.where(np.isnan(lam_fixed), 15.0 * np.exp(-e / 20.0) + 0.1 * s, lam_fixed)
    max_abs_theta = 0.2 / (1 + np.nan_to_num(lam_fixed, nan=5.0)) + 0.01 * s + 0.001 * e
    max_abs_x = 1.0 + 0.1 * v + 0.01 * e
    critic_loss = np.where(e == 0, np.nan, 1.0 / (1.0 + e + s))
    return {"improvement": improvement, "prior_return": prior,
            "episode_return": episode_return, "eval_return": eval_return,
            "lam_mean": lam_mean, "max_abs_theta": max_abs_theta, "max_abs_x": max_abs_x,
            "critic_loss": critic_loss, "v": v, "s": s, "e": e}


def _columns(perm_seed: int | None = 7, variants=None, n_seeds=N_SEEDS):
    """The synthetic sweep as a results dict (rows shuffled unless ``perm_seed`` is None)."""
    a = _arrays()
    keep = np.ones(a["v"].shape, dtype=bool)
    if variants is not None:
        keep &= np.isin(a["v"], variants)
    keep &= a["s"] < n_seeds
    flat = {k: x[keep] for k, x in a.items()}
    order = np.arange(flat["v"].size)
    if perm_seed is not None:
        order = np.random.default_rng(perm_seed).permutation(order)
    flat = {k: x[order] for k, x in flat.items()}
    vi = flat["v"]
    cols = {
        "algo": ["ddpg"] * vi.size,
        "env": ["cartpole"] * vi.size,
        "variant": [VARIANTS[i][0] for i in vi],
        "lam_mode": [VARIANTS[i][1] for i in vi],
        "lam": np.array([VARIANTS[i][2] for i in vi]),
        "lam_max": np.array([VARIANTS[i][3] for i in vi]),
        "seed": flat["s"].astype(np.int64),
        "episode": flat["e"].tolist(),
    }
    for k in ["episode_return", "prior_return", "improvement", "lam_mean", "eval_return",
              *EXTRA]:
        cols[k] = flat[k]
    # Extras given before some required keys: the writer must still put required first.
    return {k: cols[k] for k in ["critic_loss", *cols] if k in cols}


def _bits(x: np.ndarray) -> np.ndarray:
    return np.asarray(x, dtype=np.float64).view(np.int64)


# --------------------------------------------------------------------------- csv


def test_roundtrip_is_bit_identical(tmp_path):
    cols = _columns()
    # A few floats whose shortest repr matters.
    cols["improvement"][:5] = [0.1 + 0.2, 1 / 3, -0.0, 1e-300, 2.0**-1074]
    path = write_csv(tmp_path / "results.csv", cols)
    back = read_csv(path)
    assert list(back) == [*REQUIRED_COLUMNS, "critic_loss", "max_abs_theta", "max_abs_x"]
    for name, values in cols.items():
        got = back[name]
        if name in results.STRING_COLUMNS:
            assert got.dtype.kind == "U"
            assert got.tolist() == list(values)
        elif name in results.INT_COLUMNS:
            assert got.dtype == np.int64
            np.testing.assert_array_equal(got, np.asarray(values))
        else:
            want = np.asarray(values, dtype=np.float64)
            assert got.dtype == np.float64
            np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
            ok = ~np.isnan(want)
            np.testing.assert_array_equal(_bits(got[ok]), _bits(want[ok]))
    # NaN is an empty cell: adaptive rows have an empty lam, fixed rows an empty lam_max.
    lines = path.read_text().splitlines()
    assert lines[0].split(",")[: len(REQUIRED_COLUMNS)] == list(REQUIRED_COLUMNS)
    first = dict(zip(lines[0].split(","), lines[1].split(","), strict=True))
    assert "nan" not in path.read_text().lower()
    if first["lam_mode"] == "adaptive":
        assert first["lam"] == "" and first["lam_max"] == "15.0"
    else:
        assert first["lam_max"] == "" and float(first["lam"]) >= 0
    # Reread and rewrite: byte-identical file.
    again = write_csv(tmp_path / "again.csv", back)
    assert again.read_bytes() == path.read_bytes()


def test_read_accepts_lists_with_none_and_empty(tmp_path):
    cols = _columns()
    cols["eval_return"] = [None if i % 2 else "" for i in range(len(cols["seed"]))]
    back = read_csv(write_csv(tmp_path / "r.csv", cols))
    assert np.isnan(back["eval_return"]).all()


@pytest.mark.parametrize("missing", ["prior_return", "lam_max", "eval_return"])
def test_write_missing_required_column(tmp_path, missing):
    cols = _columns()
    del cols[missing]
    with pytest.raises(ValueError, match=missing):
        write_csv(tmp_path / "results.csv", cols)
    assert not any(tmp_path.iterdir())


def test_write_unequal_lengths(tmp_path):
    cols = _columns()
    cols["max_abs_x"] = cols["max_abs_x"][:-1]
    with pytest.raises(ValueError, match="max_abs_x"):
        write_csv(tmp_path / "results.csv", cols)
    assert not any(tmp_path.iterdir())


def test_write_checks_lam_columns(tmp_path):
    cols = _columns(perm_seed=None)  # row 0 is adaptive
    cols["lam"] = cols["lam"].copy()
    cols["lam"][0] = 3.0
    with pytest.raises(ValueError, match="adaptive row"):
        write_csv(tmp_path / "r.csv", cols)
    cols = _columns(perm_seed=None)
    cols["lam_mode"][0] = "Adaptive"
    with pytest.raises(ValueError, match="lam_mode"):
        write_csv(tmp_path / "r.csv", cols)
    cols = _columns(perm_seed=None)
    cols["episode"][3] = 2.5
    with pytest.raises(ValueError, match="episode"):
        write_csv(tmp_path / "r.csv", cols)
    assert not any(tmp_path.iterdir())


def test_read_missing_column_and_malformed_row(tmp_path):
    path = write_csv(tmp_path / "results.csv", _columns())
    header, *rows = path.read_text().splitlines()
    names = header.split(",")
    j = names.index("lam_mean")
    bad = tmp_path / "no_lam_mean.csv"
    bad.write_text("\n".join(",".join(f for i, f in enumerate(line.split(",")) if i != j)
                             for line in [header, *rows]) + "\n")
    with pytest.raises(ValueError, match=r"no_lam_mean\.csv.*lam_mean"):
        read_csv(bad)

    short = tmp_path / "short.csv"
    short.write_text("\n".join([header, rows[0], rows[1], rows[2].rsplit(",", 1)[0],
                                rows[3]]) + "\n")
    with pytest.raises(ValueError, match=r"short\.csv, line 4"):
        read_csv(short)

    garbage = tmp_path / "garbage.csv"
    fields = rows[0].split(",")
    fields[names.index("improvement")] = "abc"
    garbage.write_text("\n".join([header, rows[0], ",".join(fields)]) + "\n")
    with pytest.raises(ValueError, match=r"line 3.*improvement"):
        read_csv(garbage)

    with pytest.raises(FileNotFoundError):
        read_csv(tmp_path / "nope.csv")
    assert read_csv(tmp_path)["seed"].size == N_SEEDS * N_EPISODES * len(VARIANTS)


class _Unprintable:
    def __str__(self):
        raise RuntimeError("boom")


def test_atomic_write_no_temp_files_and_no_clobber(tmp_path):
    path = tmp_path / "results.csv"
    write_csv(path, _columns())
    write_csv(path, _columns(perm_seed=3))  # overwrite
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results.csv"]
    before = path.read_bytes()
    mode = path.stat().st_mode

    cols = _columns(perm_seed=11)
    cols["variant"][-1] = _Unprintable()  # fails on the last row, after most is written
    with pytest.raises(RuntimeError, match="boom"):
        write_csv(path, cols)
    assert path.read_bytes() == before
    assert path.stat().st_mode == mode
    assert sorted(p.name for p in tmp_path.iterdir()) == ["results.csv"]
    # A fresh file gets an ordinary mode, not mkstemp's 0600.
    fresh = write_csv(tmp_path / "sub" / "fresh.csv", _columns())
    assert fresh.stat().st_mode & 0o044


# --------------------------------------------------------------------------- summary


def test_final_window():
    assert results.final_window(40, 0.1) == 4
    assert results.final_window(30, 0.1) == 3
    assert results.final_window(45, 0.1) == 5
    assert results.final_window(5, 0.1) == 1
    assert results.final_window(40, 1.0) == 40
    with pytest.raises(ValueError):
        results.final_window(40, 0.0)


@pytest.mark.parametrize("fraction, n_last", [(0.1, 4), (0.25, 10), (1.0, 40)])
def test_summarize_matches_numpy(fraction, n_last):
    a = _arrays()
    summary = summarize(_columns(), final_fraction=fraction)
    # Order: fixed by increasing lam (lam=0, lam=2, lam=8), then adaptive.
    assert [r["variant"] for r in summary] == ["lam=0", "lam=2", "lam=8", "adaptive"]
    index = {name: i for i, (name, *_) in enumerate(VARIANTS)}
    for r in summary:
        i = index[r["variant"]]
        _, mode, lam, lam_max = VARIANTS[i]
        assert r["lam_mode"] == mode
        assert (math.isnan(r["lam"]) and math.isnan(lam)) or r["lam"] == lam
        assert (math.isnan(r["lam_max"]) and math.isnan(lam_max)) or r["lam_max"] == lam_max
        assert r["n_seeds"] == N_SEEDS and r["n_episodes"] == N_EPISODES
        imp = a["improvement"][i]  # [S, E], episodes already in order
        per_seed = imp[:, -n_last:].mean(axis=1)
        np.testing.assert_allclose(r["final_mean_improvement"], per_seed.mean(), rtol=1e-12)
        np.testing.assert_allclose(r["final_std_across_seeds"], per_seed.std(), rtol=1e-12)
        np.testing.assert_allclose(r["all_episode_std"], imp.std(), rtol=1e-12)
        np.testing.assert_allclose(r["mean_improvement_all"], imp.mean(), rtol=1e-12)
        np.testing.assert_allclose(r["final_mean_return"],
                                   a["episode_return"][i][:, -n_last:].mean(), rtol=1e-12)
        np.testing.assert_allclose(r["final_mean_prior_return"],
                                   a["prior_return"][i][:, -n_last:].mean(), rtol=1e-12)
        np.testing.assert_allclose(r["lam_mean"], a["lam_mean"][i].mean(), rtol=1e-12)
        for col in ["max_abs_theta", "max_abs_x"]:
            np.testing.assert_allclose(r[f"mean_{col}"], a[col][i].mean(), rtol=1e-12)
            assert r[f"max_{col}"] == a[col][i].max()
        assert "mean_critic_loss" not in r  # only max_* columns get mean_/max_ entries
        np.testing.assert_allclose(r["final_mean_eval_return"],
                                   np.nanmean(a["eval_return"][i][:, -n_last:]), rtol=1e-12)


def test_summarize_edge_cases():
    cols = _columns()
    no_eval = dict(cols, eval_return=np.full(len(cols["seed"]), np.nan))
    assert all(math.isnan(r["final_mean_eval_return"]) for r in summarize(no_eval))
    one_seed = summarize(_columns(n_seeds=1))
    assert all(r["n_seeds"] == 1 and r["final_std_across_seeds"] == 0 for r in one_seed)
    dup = {k: [*v, v[0]] for k, v in cols.items()}
    with pytest.raises(ValueError, match="more than once"):
        summarize(dup)
    bad = {k: list(v) for k, v in cols.items()}
    i = bad["variant"].index("lam=2")
    bad["lam"][i] = 3.0
    with pytest.raises(ValueError, match="inconsistent"):
        summarize(bad)
    with pytest.raises(ValueError, match="improvement"):
        summarize({k: v for k, v in cols.items() if k != "improvement"})


def test_summary_markdown():
    md = summary_markdown(summarize(_columns()))
    lines = md.strip().splitlines()
    assert len(lines) == 2 + len(VARIANTS)
    n_cells = lines[0].count(" | ")
    assert all(line.count(" | ") == n_cells for line in lines[2:])
    assert "final improvement" in lines[0] and r"\|θ\|" in lines[0]
    assert lines[2].startswith("| lam=0 |") and lines[-1].startswith("| adaptive |")
    assert "nan" not in md.lower()


# --------------------------------------------------------------------------- plots


def test_moving_average_matches_naive():
    x = np.random.default_rng(0).normal(size=(2, 23))
    x[1, 5] = np.nan
    for w in [1, 2, 4, 5]:
        got = plot.moving_average(x, w)
        want = np.empty_like(x)
        for j in range(x.shape[1]):
            seg = x[:, max(0, j - w // 2): j + (w - 1) // 2 + 1]
            for r in range(x.shape[0]):
                ok = seg[r][~np.isnan(seg[r])]
                want[r, j] = ok.mean() if ok.size else np.nan
        np.testing.assert_allclose(got, want, rtol=1e-12)
    assert plot.auto_smooth_window(40) == 1 and plot.auto_smooth_window(300) == 10


def test_labels():
    assert plot.variant_label({"lam_mode": "fixed", "lam": 4.0}) == r"$\lambda = 4$"
    assert "15" in plot.variant_label({"lam_mode": "adaptive", "lam": math.nan,
                                       "lam_max": 15.0})


def _assert_png(path: Path):
    assert path.is_file() and path.stat().st_size > 1000
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_plot_dir_writes_the_three_pngs(tmp_path):
    write_csv(tmp_path / "results.csv", _columns())
    paths = plot.plot_dir(tmp_path)
    assert [p.name for p in paths] == ["improvement.png", "lambda_tradeoff.png", "lambda.png"]
    for p in paths:
        _assert_png(p)


@pytest.mark.parametrize("case", ["single_variant", "no_adaptive", "only_adaptive",
                                  "one_seed", "nan_eval"])
def test_plot_edge_cases(tmp_path, case):
    if case == "single_variant":
        cols = _columns(variants=[3])
    elif case == "no_adaptive":
        cols = _columns(variants=[1, 2, 3])
    elif case == "only_adaptive":
        cols = _columns(variants=[0])
    elif case == "one_seed":
        cols = _columns(n_seeds=1)
    else:
        cols = _columns()
        cols["eval_return"] = np.full(len(cols["seed"]), np.nan)
    write_csv(tmp_path / "results.csv", cols)
    for p in plot.plot_dir(tmp_path):
        _assert_png(p)


def test_plot_dir_missing_csv(tmp_path):
    with pytest.raises(FileNotFoundError, match=r"results\.csv"):
        plot.plot_dir(tmp_path)


def _plot_cli(*args):
    env = dict(os.environ, MPLBACKEND="Agg")
    return subprocess.run([sys.executable, "-m", "corerl_jax.outputs.plot", *args],
                          capture_output=True, text=True, cwd=REPO, env=env, timeout=120)


def test_cli(tmp_path):
    write_csv(tmp_path / "results.csv", _columns())
    proc = _plot_cli(str(tmp_path), "--no-stability")
    assert proc.returncode == 0, proc.stderr
    printed = proc.stdout.split()
    assert printed == [str(tmp_path / "improvement.png"), str(tmp_path / "lambda_tradeoff.png"),
                       str(tmp_path / "lambda.png")]
    for p in printed:
        _assert_png(Path(p))
    assert not (tmp_path / "stability.png").exists()
    missing = _plot_cli(str(tmp_path / "x"))
    assert missing.returncode != 0 and "results.csv" in missing.stderr


@pytest.mark.cli
def test_cli_draws_the_stability_figure_of_a_cartpole_sweep(tmp_path):
    # a cartpole sweep also gets the Theorem 2 figure (paper Fig. 4): the robust
    # certificate and the adversary at each fixed lambda (tests/test_stability_robust.py
    # checks those), so one fixed lambda here (lam=2, and the adaptive variant)
    write_csv(tmp_path / "results.csv", _columns(variants=[0, 3]))
    proc = _plot_cli(str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    printed = proc.stdout.split()
    assert printed == [str(tmp_path / "improvement.png"), str(tmp_path / "lambda_tradeoff.png"),
                       str(tmp_path / "lambda.png"), str(tmp_path / "stability.png")]
    for p in printed:
        _assert_png(Path(p))


def test_bulk_leaves_out_one_far_outlier_among_four_variants():
    from corerl_jax.outputs.plot import _bulk

    # the interpolated IQR of these four is ~6500 and kept lam=0 "in the bulk"
    finals = {"lam=0": -26138.0, "lam=4": -11.4, "lam=16": -0.6, "adaptive": 22.6}
    assert _bulk(finals) == ["lam=4", "lam=16", "adaptive"]
