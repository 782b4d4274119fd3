"""Car-following data sources: the JAX generator, the OpenACC loader, the .mat layout."""

import csv
from pathlib import Path

import jax
import numpy as np
import pytest
import scipy.io

import envs_jax
from envs_jax import car_data as cd

SHARED_OPENACC = Path(__file__).resolve().parents[2] / "shared" / "data" / "openacc-zalazone-human"
SMALL = cd.GeneratorSettings(n_platoons=2, duration_s=100.0)  # 2 x 10 windows x 4 chains


@pytest.fixture(scope="module")
def small_generated():
    noisy, clean = cd.generate_episodes(jax.random.PRNGKey(0), SMALL, with_clean=True)
    return noisy, clean


def _split(episodes):
    """``(x, v, a)``, each ``[N, 100, 5]``, of episodes ``[N, 100, 15]``."""
    return (episodes[..., list(cd.POSITION_COLUMNS)], episodes[..., list(cd.SPEED_COLUMNS)],
            episodes[..., list(cd.ACCEL_COLUMNS)])


# --- layout ----------------------------------------------------------------------------
def test_column_layout_is_x_v_a_per_car_leader_first():
    assert [cd.column(1, q) for q in "xva"] == [0, 1, 2]
    assert [cd.column(4, q) for q in "xva"] == [9, 10, 11]  # the learner's car
    assert cd.column(5, "a") == 14
    with pytest.raises(ValueError):
        cd.column(6, "x")


def test_check_episodes_shifts_car4_to_zero_and_rejects_bad_arrays():
    eps = np.zeros((2, 100, 15))
    eps[:, :, list(cd.POSITION_COLUMNS)] = 1e4 + np.arange(5)[::-1]  # car 4 at 10001
    out = cd.check_episodes(eps, "test")
    assert out.dtype == np.float32
    np.testing.assert_array_equal(out[0, 0, list(cd.POSITION_COLUMNS)], [3, 2, 1, 0, -1])
    with pytest.raises(ValueError, match=r"test: episodes must have shape \(N, 100, 15\)"):
        cd.check_episodes(np.zeros((2, 99, 15)), "test")
    with pytest.raises(ValueError, match="test: no episode"):
        cd.check_episodes(np.zeros((0, 100, 15)), "test")
    eps[1, 5, 3] = np.nan
    with pytest.raises(ValueError, match="episode 1, row 5, column 3"):
        cd.check_episodes(eps, "test")


# --- generator -------------------------------------------------------------------------
def test_generator_is_physically_plausible(small_generated):
    noisy, clean = small_generated
    assert noisy.shape == clean.shape == (SMALL.n_episodes, 100, 15) == (80, 100, 15)
    for eps in (noisy, clean):
        x, v, a = _split(eps)
        assert np.all(np.isfinite(eps))
        assert v.min() >= 0.0
        assert a.min() >= -SMALL.brake_max - 1e-4 and a.max() <= SMALL.accel_max + 1e-4
        headways = x[..., :-1] - x[..., 1:]
        assert headways.min() > 2.0  # human drivers never come closer than a collision
    # The noise-free data are the simulation's Euler steps: x+ = x + v dt, v+ = v + a dt.
    x, v, a = _split(clean)
    np.testing.assert_allclose(np.diff(x, axis=1), v[:, :-1] * 0.1, atol=1e-4)
    np.testing.assert_allclose(np.diff(v, axis=1), a[:, :-1] * 0.1, atol=1e-4)
    # It is traffic: speeds spread over a range, some hard braking, no constant cruising.
    assert v.max() > 15.0 and v.min() < 8.0 and a.min() < -3.0
    # sensor noise is there, and small
    d = noisy - clean
    assert 0.02 < d[..., list(cd.POSITION_COLUMNS)].std() < 0.1


def test_generator_is_reproducible_and_differs_across_keys(small_generated):
    again = cd.generate_episodes(jax.random.PRNGKey(0), SMALL)
    np.testing.assert_array_equal(again, small_generated[0])
    other = cd.generate_episodes(jax.random.PRNGKey(1), SMALL)
    assert np.abs(other - again).mean() > 1.0


def test_chains_overlap_like_the_papers_cut(small_generated):
    """Episode ``w * 4 + c`` is window w of cars c+1..c+5: chains c and c+1 share 4 cars."""
    _, clean = small_generated
    x, v, a = _split(clean)
    n_chains = SMALL.n_cars - cd.N_CARS + 1
    assert n_chains == 4
    for c in range(n_chains - 1):
        ep, nxt = 3 * n_chains + c, 3 * n_chains + c + 1  # window 3
        np.testing.assert_array_equal(v[ep, :, 1:], v[nxt, :, :-1])
        np.testing.assert_array_equal(a[ep, :, 1:], a[nxt, :, :-1])
        h_ep, h_nxt = x[ep, :, :-1] - x[ep, :, 1:], x[nxt, :, :-1] - x[nxt, :, 1:]
        np.testing.assert_allclose(h_ep[:, 1:], h_nxt[:, :-1], atol=1e-4)
    # consecutive windows of a chain are consecutive in time: speeds continue
    dv = v[1 * n_chains, 0] - v[0, -1]  # window 1 starts where window 0 ended (+1 step)
    assert np.all(np.abs(dv) < 1.0)


def test_generated_source_by_string_and_default_size():
    eps, report = cd.load_episodes("generated", seed=3)
    assert eps.shape == (cd.GeneratorSettings().n_episodes, 100, 15) == (1920, 100, 15)
    assert eps.dtype == np.float32
    np.testing.assert_array_equal(eps[:, 0, cd.column(4, "x")], 0.0)
    assert report.kept == report.windows == 1920 and not any(report.dropped.values())


# --- OpenACC ---------------------------------------------------------------------------
def test_openacc_fixture_rejects_gap_missing_and_negative_spacing(tmp_path):
    path = cd.write_openacc_fixture(tmp_path / "fixture.csv")
    eps, report = cd.load_openacc(path)
    assert report.chains == ("fixture.csv: vehicles 2-6", "fixture.csv: vehicles 3-7")
    assert report.windows == 12
    assert report.dropped == {"time_gap": 2, "missing_values": 1, "negative_spacing": 1,
                              "outlier": 0}
    assert report.kept == 8 == len(eps)
    assert report.kept + sum(report.dropped.values()) == report.windows
    assert "kept 8 of 12 windows" in report.summary()
    # A kept window is the CSV: speeds as recorded, headways equal to the IVS columns.
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header, table = rows[5], rows[6:]
    speed3 = np.array([float(r[header.index("Speed3")]) for r in table[100:200]])
    ivs4 = np.array([float(r[header.index("IVS4")]) for r in table[100:200]])
    # kept episodes in order: chain 2-6 windows 1, 3, 4, 5, then chain 3-7 ...
    first_kept_chain26 = eps[0]  # window 1 of vehicles 2-6 (window 0 had the NaN)
    # chain cars 1..5 are vehicles 2..6: car 2 is vehicle 3, car 3 is vehicle 4
    np.testing.assert_allclose(first_kept_chain26[:, cd.column(2, "v")], speed3, rtol=1e-6)
    x = first_kept_chain26[:, list(cd.POSITION_COLUMNS)]
    np.testing.assert_allclose(x[:, 1] - x[:, 2], ivs4, atol=1e-3)
    # the env reads the same through the data string, and keeps the report
    env = envs_jax.make("car_following", data=f"openacc:{tmp_path}")
    assert env.n_data_episodes == 8 and env.data_report.dropped == report.dropped


def test_openacc_resamples_a_20hz_file(tmp_path):
    path = tmp_path / "20hz.csv"
    t = np.arange(0.0, 30.0 + 1e-9, 0.05)
    ids = range(2, 7)
    header = ["Time", *[f"Speed{i}" for i in ids], *[f"IVS{i}" for i in ids]]
    speeds = 10.0 + 0.5 * np.sin(t)[:, None] * np.ones(5)
    ivs = np.full((len(t), 5), 15.0)
    lines = [["Date", 1], ["Vehicle_order", "A"], ["Number_of_vehicles", 6], ["ACC", 0],
             ["Distance_setting", ""], header]
    lines += [[f"{x:.6f}" for x in (a, *s, *g)] for a, s, g in zip(t, speeds, ivs, strict=True)]
    with open(path, "w", newline="") as f:
        csv.writer(f).writerows(lines)
    eps, report = cd.load_openacc(path)
    assert report.windows == report.kept == 3  # 301 samples at 10 Hz, chain 2-6 only
    x, v, _ = _split(eps)
    np.testing.assert_allclose(x[..., :-1] - x[..., 1:], 15.0, atol=1e-4)
    np.testing.assert_allclose(v[1, :, 0], 10.0 + 0.5 * np.sin(10.0 + 0.1 * np.arange(100)),
                               atol=2e-3)  # linear interpolation of a 20 Hz sine


def test_window_verdicts_cover_every_reason():
    v = np.full((100, 5), 10.0)
    ivs = np.full((100, 4), 20.0)
    no_jump = np.zeros(99, bool)
    assert cd._window_verdict(v, ivs, no_jump) == ""
    assert cd._window_verdict(v, ivs, no_jump | (np.arange(99) == 7)) == "time_gap"
    bad = ivs.copy()
    bad[3, 1] = np.nan
    assert cd._window_verdict(v, bad, no_jump) == "missing_values"
    bad[3, 1] = -0.2
    assert cd._window_verdict(v, bad, no_jump) == "negative_spacing"
    bad[3, 1] = 25.0  # a 5 m jump the equal speeds do not explain (GNSS glitch)
    assert cd._window_verdict(v, bad, no_jump) == "outlier"
    fast = v.copy()
    fast[50:, 2] = 80.0
    assert cd._window_verdict(fast, ivs, no_jump) == "outlier"


def _write(path, lines):
    path.write_text("\n".join(lines) + "\n")
    return path


def test_openacc_malformed_files_name_file_and_column(tmp_path):
    head = ["Date,1", "Vehicle_order,A", "Number_of_vehicles,6", "ACC,0", "Distance_setting,"]
    bad_key = _write(tmp_path / "k.csv", ["Datum,1", *head[1:], "Time,Speed2", "0.0,1.0"])
    with pytest.raises(ValueError, match=r"k\.csv: line 1: expected the header key 'Date'"):
        cd.load_openacc(bad_key)
    bad_cell = _write(tmp_path / "c.csv", [*head, "Time,Speed2,IVS2", "0.0,1.0,5", "0.1,x,5"])
    with pytest.raises(ValueError, match=r"c\.csv: line 8, column 'Speed2': not a number"):
        cd.load_openacc(bad_cell)
    no_time = _write(tmp_path / "t.csv", [*head, "Clock,Speed2", "0.0,1.0"])
    with pytest.raises(ValueError, match=r"t\.csv: line 6: .*'Time'"):
        cd.load_openacc(no_time)
    no_chain = _write(tmp_path / "n.csv", [*head, "Time,Speed2,Speed3,IVS3",
                                           *[f"{0.1 * i:.1f},1.0,1.0,5.0" for i in range(150)]])
    with pytest.raises(ValueError, match="no episode survives: no 5-car chain"):
        cd.load_openacc(no_chain)
    with pytest.raises(ValueError, match="no such file or folder"):
        cd.load_openacc(tmp_path / "absent")
    with pytest.raises(ValueError, match="no episode survives"):  # via the env, named
        envs_jax.make("car_following", data=f"openacc:{no_chain}")


@pytest.mark.skipif(not SHARED_OPENACC.is_dir(), reason="shared OpenACC data not present")
def test_openacc_shared_zalazone_data():
    eps, report = cd.load_openacc(SHARED_OPENACC)
    assert len(report.files) == 3 and report.kept == len(eps) > 50
    assert report.kept + sum(report.dropped.values()) == report.windows
    assert report.dropped["missing_values"] > 0  # the files' known 100-200-row gaps
    x, v, _ = _split(eps)
    assert (x[..., :-1] - x[..., 1:]).min() > 0.0 and v.min() >= 0.0


# --- .mat ------------------------------------------------------------------------------
def test_mat_round_trip_and_errors(tmp_path, small_generated):
    eps = small_generated[0][:7]
    path = tmp_path / "car.mat"
    scipy.io.savemat(path, {"car_dat": eps})
    got, report = cd.load_mat(path)
    np.testing.assert_allclose(got, cd.check_episodes(eps, "x"), atol=1e-4)
    assert report.kept == 7
    single = tmp_path / "one.mat"
    scipy.io.savemat(single, {"car_dat": eps[:1]})  # squeezed to 100 x 15 on load
    assert cd.load_mat(single)[0].shape == (1, 100, 15)
    env = envs_jax.make("car_following", data=f"mat:{path}")
    assert env.n_data_episodes == 7
    wrong_name = tmp_path / "w.mat"
    scipy.io.savemat(wrong_name, {"cars": eps})
    with pytest.raises(ValueError, match=r"no variable 'car_dat'; found \['cars'\]"):
        cd.load_mat(wrong_name)
    wrong_shape = tmp_path / "s.mat"
    scipy.io.savemat(wrong_shape, {"car_dat": eps[:, :, :12]})
    with pytest.raises(ValueError, match=r"car_dat.*\(N, 100, 15\).*\(7, 100, 12\)"):
        cd.load_mat(wrong_shape)
    with pytest.raises(ValueError, match="no such file"):
        cd.load_mat(tmp_path / "absent.mat")


def test_data_string_errors():
    for bad in ("generate", "openacc", "mat:", "csv:x.csv", 3):
        with pytest.raises(ValueError, match=r"data: expected one of \['generated', "):
            cd.load_episodes(bad)
