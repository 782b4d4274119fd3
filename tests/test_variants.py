"""The variant type, and a grid with two adaptive variants through every host-side output.

Today's config has one adaptive variant; the host side takes any list. The two-adaptive
grid is a real tiny sweep whose adaptive cell is copied into a second adaptive variant
(``adaptive_b``: another cap, other numbers), then run through rows, results.csv, the
summary, the recommendation, the progress line, the trackers' run names and every figure.
"""

from __future__ import annotations

import csv
import dataclasses
import math
from types import SimpleNamespace

import numpy as np
import pytest
from matplotlib.figure import Figure

from corerl_jax import config as config_lib
from corerl_jax import grid as grid_lib
from corerl_jax import sweep as sweep_lib
from corerl_jax.mixing import Mixing
from corerl_jax.outputs import plot, plot_style, results, stats
from corerl_jax.stability import figures as stability_figures
from corerl_jax.sweep.rows import result_columns
from corerl_jax.sweep.runner import _progress_postfix
from corerl_jax.sweep.trackers import run_specs
from corerl_jax.variants import LAM_MODES, SET_BY_VARIANT, Variant, split

TINY = "tests/configs/tiny.yaml"
B = Variant("adaptive_b", "adaptive", "b", math.nan, 9.0)
SHIFT = 50.0  # adaptive_b's improvement over adaptive's, in every episode


def _same(a: Variant, b: Variant) -> bool:
    """Field-wise equality with NaN == NaN."""
    return all(x == y or (isinstance(x, float) and math.isnan(x) and math.isnan(y))
               for x, y in zip(dataclasses.astuple(a), dataclasses.astuple(b), strict=True))


# --------------------------------------------------------------------------- the type


def test_grid_hparams_set_exactly_each_variants_traced_flags():
    cfg = config_lib.load(TINY)
    vs = [*grid_lib.variants(cfg), B]
    assert [v.name for v in vs] == ["lam=0", "lam=4", "adaptive", "adaptive_b"]
    hp = grid_lib.hparams(cfg, vs)
    seeds = cfg.sweep.seeds
    assert set(B.traced_flags()) == {f"mixing.{n}" for n in SET_BY_VARIANT}
    assert set(SET_BY_VARIANT) <= set(Mixing.traced_names())
    for g in range(len(vs) * seeds):
        flags = vs[g // seeds].traced_flags()
        assert hp.mixing.adaptive[g] == flags["mixing.adaptive"]
        assert hp.mixing.lam[g] == np.float32(flags["mixing.lam"])
    assert hp.mixing.adaptive.dtype == bool


@pytest.mark.parametrize("v", [Variant.fixed(0.0), Variant.fixed(4.0), Variant.fixed(0.5),
                               Variant.adaptive(15.0), B])
def test_from_row_round_trips_through_results_csv(v, tmp_path):
    assert _same(Variant.from_row(v.name, v.lam_mode, v.lam, v.lam_max), v)
    cols = {"algo": ["ddpg"], "env": ["cartpole"], "variant": [v.name],
            "lam_mode": [v.lam_mode], "lam": [v.lam], "lam_max": [v.lam_max], "seed": [0],
            "episode": [0], **{k: [1.0] for k in results.REQUIRED_COLUMNS[8:]}}
    back = results.read_csv(results.write_csv(tmp_path / "results.csv", cols))
    row = {k: back[k][0] for k in ("variant", "lam_mode", "lam", "lam_max")}
    assert _same(Variant.from_record(row), v)
    with open(tmp_path / "results.csv", newline="") as f:  # the file's text cells
        text = next(csv.DictReader(f))
    assert _same(Variant.from_row(text["variant"], text["lam_mode"], text["lam"],
                                  text["lam_max"]), v)


def test_the_type_answers_what_the_strings_did():
    assert LAM_MODES == ("fixed", "adaptive") and results.LAM_MODES is LAM_MODES
    fixed, ad = Variant.fixed(4.0), Variant.adaptive(15.0)
    assert (fixed.name, fixed.is_fixed, fixed.rule, fixed.short_label) == ("lam=4", True,
                                                                           None, "λ4")
    assert (ad.name, ad.is_adaptive, ad.rule, ad.short_label) == ("adaptive", True,
                                                                  "paper", "ad")
    assert (B.short_label, Variant.adaptive(9.0, rule="b").name) == ("ad_b", "adaptive_b")
    assert Variant("mine", "adaptive", "paper", math.nan, 1.0).short_label == "mine"
    assert fixed.traced_flags() == {"mixing.adaptive": False, "mixing.lam": 4.0}
    assert ad.traced_flags() == {"mixing.adaptive": True, "mixing.lam": 0.0}
    assert plot_style.variant_label(ad) == r"adaptive ($\lambda_{\max} = 15$)"
    assert plot_style.variant_label(B) == r"adaptive_b ($\lambda_{\max} = 9$)"
    recs = [{"variant": v.name, "lam_mode": v.lam_mode} for v in (fixed, ad, B)]
    assert split(recs) == (recs[:1], recs[1:])


def test_unknown_lam_mode_is_a_value_error_naming_the_column_and_row():
    with pytest.raises(ValueError, match=r"column 'lam_mode', row 7: expected one of "
                                         r"\('fixed', 'adaptive'\), got 'Adaptive'"):
        Variant.from_row("adaptive", "Adaptive", "", 15.0, row=7)
    with pytest.raises(ValueError, match="column 'lam_mode': expected"):
        Variant.from_record({"variant": "x", "lam_mode": "scheduled"})
    with pytest.raises(ValueError, match="a fixed variant has no rule"):
        Variant("lam=1", "fixed", "paper", 1.0, math.nan)
    with pytest.raises(ValueError, match="an adaptive variant needs a rule"):
        Variant("adaptive", "adaptive", None, math.nan, 1.0)


# --------------------------------------------------------------------------- two adaptive


@pytest.fixture(scope="module")
def two_adaptive(tmp_path_factory):
    """A real tiny sweep (lam=0, lam=4, adaptive; 2 seeds, 4 episodes) plus ``adaptive_b``:
    its output object, results.csv written from it (with probes.npz) and the folder."""
    cfg = config_lib.load(TINY)
    cfg = config_lib.validate(dataclasses.replace(
        cfg, sweep=dataclasses.replace(cfg.sweep, episodes=4, chunk_episodes=2)))
    out = sweep_lib.run(cfg, progress=False, log=lambda *_: None)
    ad = [v.name for v in out.variants].index("adaptive")
    shift = {"improvement": SHIFT, "episode_return": SHIFT}
    metrics = {k: np.concatenate([m, m[ad:ad + 1] + shift.get(k, 0.0)])
               for k, m in out.metrics.items() if m.ndim >= 3}
    metrics["lam_mean"][-1] *= B.lam_max / cfg.mixing.lam_max
    two = SimpleNamespace(cfg=out.cfg, variants=[*out.variants, B], points=out.points,
                          metrics=metrics)
    folder = tmp_path_factory.mktemp("two_adaptive")
    results.write_csv(folder / "results.csv", result_columns(two))
    np.savez_compressed(folder / "probes.npz", probe_u_mix=metrics["probe_u_mix"],
                        probe_states=out.probe_states,
                        variants=np.array([v.name for v in two.variants]),
                        lam=np.array([v.lam for v in two.variants]))
    return two, folder


def test_two_adaptive_variants_in_rows_summary_and_recommend(two_adaptive):
    two, folder = two_adaptive
    cols = results.read_csv(folder)
    rows = {str(n): Variant.from_row(n, m, x, xm) for n, m, x, xm in
            zip(cols["variant"], cols["lam_mode"], cols["lam"], cols["lam_max"], strict=True)}
    assert [v.rule for v in rows.values()] == [None, None, "paper", "b"]
    assert rows["adaptive_b"].lam_max == 9.0 and rows["adaptive"].lam_max == 15.0
    recs = stats.cell_summary(cols)
    by = {r["variant"]: r for r in recs}
    assert list(by) == ["lam=0", "lam=4", "adaptive_b", "adaptive"]  # adaptive by lam_max
    assert by["adaptive_b"]["final_mean"] == pytest.approx(by["adaptive"]["final_mean"] + SHIFT)
    assert by["adaptive_b"]["poi_vs_lam0"] >= by["adaptive"]["poi_vs_lam0"]
    stats.write_summary(folder / stats.SUMMARY_FILENAME, recs)
    with open(folder / stats.SUMMARY_FILENAME, newline="") as f:
        summary = list(csv.DictReader(f))
    assert [(r["variant"], r["lam_mode"], r["lam_max"]) for r in summary[2:]] == [
        ("adaptive_b", "adaptive", "9.0"), ("adaptive", "adaptive", "15.0")]
    assert [Variant.from_record(r).rule for r in summary] == [None, None, "b", "paper"]
    (rec,) = stats.recommend(recs)
    assert rec["variant"] in ("lam=0", "lam=4")
    assert rec["adaptive"] == {"adaptive_b": by["adaptive_b"]["final_mean_low"],
                               "adaptive": by["adaptive"]["final_mean_low"]}
    text = stats.format_table(recs)
    assert "; adaptive_b: " in text and "; adaptive: " in text
    # the progress line and the trackers' runs tell them apart too
    n = len(two.variants) * two.cfg.sweep.seeds
    chunk = {"improvement": np.arange(2 * n, dtype=float).reshape(n, 2),
             "diverged": np.zeros((n, 2))}
    line = _progress_postfix(chunk, two.variants, two.cfg.sweep.seeds)
    assert " | ad " in line and " | ad_b " in line
    specs = run_specs(two.cfg, SimpleNamespace(points=two.points, variants=two.variants))
    assert len({s["name"] for s in specs}) == len(specs)
    assert {s["params"]["lam"] for s in specs if s["variant"].startswith("adaptive")} == {
        "adaptive"}
    # the stability comparison takes the fixed λ only
    assert [g["lam"] for g in stability_figures._run_maxima(cols)] == [0.0, 4.0]


@pytest.fixture
def drawn(monkeypatch):
    """Every figure saved while the test runs, by file name."""
    saved = {}
    original = Figure.savefig

    def keep(fig, path, *args, **kwargs):
        saved[str(path).rsplit("/", 1)[-1]] = fig
        return original(fig, path, *args, **kwargs)

    monkeypatch.setattr(Figure, "savefig", keep)
    return saved


def _legend(fig) -> list[str]:
    legends = [*fig.legends, *(ax.get_legend() for ax in fig.axes)]
    return [t.get_text() for lg in legends if lg is not None for t in lg.get_texts()]


def test_two_adaptive_variants_in_every_figure(two_adaptive, drawn, tmp_path):
    _, folder = two_adaptive
    paths = plot.plot_dir(folder)
    assert {p.name for p in paths} == {"improvement.png", "lambda_tradeoff.png",
                                       "lambda.png", "variance_scaling.png"}
    labels = {r"adaptive ($\lambda_{\max} = 15$)", r"adaptive_b ($\lambda_{\max} = 9$)"}
    for name in ("improvement.png", "lambda_tradeoff.png", "lambda.png"):
        assert labels <= set(_legend(drawn[name])), name
    colors = plot_style._styles(results.variant_order(results.read_csv(folder)))
    assert colors["adaptive"]["color"] != colors["adaptive_b"]["color"]
    # with an axis: the same rows at two values of ddpg.tau, the second shifted
    cols = results.read_csv(folder)
    n = len(cols["variant"])
    both = {k: np.concatenate([v, v + (10.0 if k in ("improvement", "episode_return")
                                       else 0)]) if k not in results.STRING_COLUMNS
            else np.concatenate([v, v]) for k, v in cols.items()}
    both["ddpg.tau"] = np.repeat([0.005, 0.01], n)
    results.write_csv(tmp_path / "results.csv", both)
    names = {p.name for p in plot.plot_dir(tmp_path)}
    assert {"axis_ddpg.tau.png", "heatmap_ddpg.tau.png",
            "lambda_tradeoff_ddpg.tau=0.01.png"} <= names
    assert {"adaptive", "adaptive_b"} <= set(_legend(drawn["axis_ddpg.tau.png"]))
    assert labels <= set(_legend(drawn["lambda_tradeoff_ddpg.tau=0.005.png"]))
