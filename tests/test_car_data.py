"""Car-following data sources: the JAX generator, the OpenACC loader, the .mat layout."""

import csv
from pathlib import Path

import jax
import numpy as np
import pytest
import scipy.io

import envs_jax
from envs_jax import car_data as cd

SHARED_DATA = Path(__file__).resolve().parents[2] / "shared" / "data"
SHARED_OPENACC = SHARED_DATA / "openacc-zalazone-human"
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
def _csv_columns(path):
    """The table of an OpenACC CSV as ``{column: [n]}`` (empty cells NaN), read plainly."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header, table = rows[5], rows[6:]
    return {h: np.array([float(r[i]) if r[i] else np.nan for r in table])
            for i, h in enumerate(header)}


def test_openacc_fixture_rejects_gap_missing_and_negative_spacing(tmp_path):
    path = cd.write_openacc_fixture(tmp_path / "fixture.csv")
    eps, report = cd.load_openacc(path)
    assert report.chains == ("fixture.csv: vehicles 2-6", "fixture.csv: vehicles 3-7")
    assert report.windows == 12
    assert report.dropped == {"time_gap": 2, "missing_values": 1, "negative_spacing": 1,
                              "outlier": 0, "kinematics": 0}
    assert report.kept == 8 == len(eps)
    assert report.kept + sum(report.dropped.values()) == report.windows
    assert "kept 8 of 12 windows" in report.summary()
    assert report.episode_acc == (False,) * 8 and report.gap_series_from_positions == 0
    # kept episodes in order: chain 2-6 windows 1, 3, 4, 5 (window 0 had the NaN) ...
    assert report.episode_labels[0] == "fixture.csv: vehicles 2-6, t 110.0 s"
    # Checked against the file's own POSITIONS, not against its IVS columns: chain cars
    # 1..5 are vehicles 2..6, so the headway of chain cars 2 and 3 is the E/N distance of
    # vehicles 3 and 4 minus vehicle 3's length.
    col = _csv_columns(path)
    rows = slice(100, 200)
    dist34 = np.hypot(col["E3"] - col["E4"], col["N3"] - col["N4"])[rows]
    x = eps[0][:, list(cd.POSITION_COLUMNS)]
    np.testing.assert_allclose(x[:, 1] - x[:, 2], dist34 - cd.fixture.vehicle_length(3),
                               atol=1e-3)
    np.testing.assert_allclose(eps[0][:, cd.column(2, "v")], col["Speed3"][rows], rtol=1e-6)
    # the env reads the same through the data string, and keeps the report
    env = envs_jax.make("car_following", data=f"openacc:{tmp_path}")
    assert env.n_data_episodes == 8 and env.data_report.dropped == report.dropped


def test_openacc_mis_paired_gaps_fail_the_kinematic_check(tmp_path):
    """Read IVS_i as the gap in FRONT of vehicle i (the old, wrong reading): the windows in
    which the cars' speeds differ fail the physics check (a window of steady cruising
    cannot tell the pairings apart), while the right reading keeps every window."""
    path = cd.write_openacc_fixture(tmp_path / "fixture.csv", defects=False)
    table = cd.read_openacc_csv(path)
    _, _, right, _ = cd.openacc.openacc_windows(table)
    assert right.kept == right.windows == 14
    table.spacing = {i - 1: g for i, g in table.spacing.items()}  # the wrong reading
    _, _, wrong, _ = cd.openacc.openacc_windows(table)
    assert wrong.windows == 14 and wrong.dropped["kinematics"] >= 10


def test_openacc_layout_variants_leader_columns_missing_vehicle_gap_from_positions(tmp_path):
    """The ACC campaigns' layouts: the leader has columns (``Speed1``, ``IVS1``), a
    vehicle has no columns, one has speed and E/N but no IVS (its gap from positions)."""
    path = cd.write_openacc_fixture(tmp_path / "acc.csv", first_vehicle=1, n_vehicles=8,
                                    no_columns=(3,), no_ivs=(5,), acc=True,
                                    distance_setting="L", defects=False)
    eps, report = cd.load_openacc(path)
    (fr,) = report.file_reports
    assert fr.acc and fr.distance_setting == "L"
    assert fr.chains == ("vehicles 4-8",)  # 1-2 stop at the missing vehicle 3
    assert fr.gaps_from_positions == ("vehicles 5-6",)
    assert "vehicle 3: no speed column" in fr.unusable
    assert report.kept == 7 == len(eps) and report.dropped["kinematics"] == 0
    assert report.gap_series_from_positions == 7  # one of the four gaps, every episode
    assert report.episode_acc == (True,) * 7 and report.episode_distance_setting[0] == "L"
    # the position-derived gap is the true gap up to the calibrated offset's error
    # (lengths differ by up to 0.8 m between vehicles; the offset is their median)
    col = _csv_columns(path)
    true56 = np.hypot(col["E5"] - col["E6"], col["N5"] - col["N6"]) - cd.fixture.vehicle_length(5)
    x = eps[0][:, list(cd.POSITION_COLUMNS)]  # chain 4-8: vehicles 5, 6 are cars 2, 3
    np.testing.assert_allclose(x[:, 1] - x[:, 2], true56[:100], atol=0.5)
    assert report.kinematics["corr"] > 0.99 and report.kinematics["rms"] < 0.1
    # selection by the ACC flag
    human = cd.write_openacc_fixture(tmp_path / "human.csv")
    assert cd.load_openacc(tmp_path, driving="acc")[1].kept == 7
    _, both = cd.load_openacc(tmp_path, driving="both")
    assert both.kept == 15 and sum(both.episode_acc) == 7
    _, only_human = cd.load_openacc(tmp_path, driving="human")
    assert only_human.kept == 8 and only_human.file_reports[0].excluded.startswith("ACC on")
    with pytest.raises(ValueError, match=r"acc\.csv: ACC on, driving: human"):
        cd.load_openacc(path, driving="human")
    with pytest.raises(ValueError, match=r"driving: expected one of \['human', 'acc', 'both'\]"):
        cd.load_openacc(human, driving="ACC")
    env = envs_jax.make("car_following", data=f"openacc:{tmp_path}", driving="acc")
    assert env.n_data_episodes == 7


def test_generated_episodes_pass_the_kinematic_check(small_generated):
    noisy, clean = small_generated
    for eps in (noisy, clean):
        assert cd.window_kinematics_ok(eps).all()
    stats = cd.kinematic_stats(noisy)
    assert stats["corr"] > 0.95 and stats["rms"] < 0.4
    # the check is not vacuous: gaps paired with the wrong cars fail it (all but windows of
    # steady cruising, which cannot tell pairings apart), and the pooled numbers show it
    shifted = clean.copy()
    xs = list(cd.POSITION_COLUMNS)
    gaps = shifted[..., xs[:-1]] - shifted[..., xs[1:]]
    shifted[..., xs[1:]] = shifted[..., xs[:1]] - np.cumsum(np.roll(gaps, 1, axis=-1), -1)
    assert cd.window_kinematics_ok(shifted).mean() < 0.25
    assert cd.kinematic_stats(shifted)["corr"] < 0.5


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
    verdict = cd.openacc.window_verdict
    assert verdict(v, ivs, no_jump) == ""
    assert verdict(v, ivs, no_jump | (np.arange(99) == 7)) == "time_gap"
    bad = ivs.copy()
    bad[3, 1] = np.nan
    assert verdict(v, bad, no_jump) == "missing_values"
    bad[3, 1] = -0.2
    assert verdict(v, bad, no_jump) == "negative_spacing"
    fast = v.copy()
    fast[50:, 2] = 80.0
    assert verdict(fast, ivs, no_jump) == "outlier"
    # the kinematic check: a 5 m jump the equal speeds do not explain (GNSS glitch), or a
    # gap that drifts at 1 m/s while its two cars drive at the same speed
    ok = cd.openacc.window_to_episode(v, ivs)[None]
    assert cd.window_kinematics_ok(ok)[0]
    bad = ivs.copy()
    bad[3, 1] = 25.0
    assert not cd.window_kinematics_ok(cd.openacc.window_to_episode(v, bad)[None])[0]
    drift = ivs + 0.1 * np.arange(100)[:, None] * (np.arange(4) == 2)
    assert not cd.window_kinematics_ok(cd.openacc.window_to_episode(v, drift)[None])[0]


def _write(path, lines):
    path.write_text("\n".join(lines) + "\n")
    return path


def test_openacc_truncated_last_row_and_nan_text_are_reported(tmp_path):
    # a file cut mid-row (a partial copy): the cut row is left out and the report says so
    path = cd.write_openacc_fixture(tmp_path / "cut.csv")
    text = path.read_text()
    last = text.rstrip("\n").rfind("\n")
    path.write_text(text[: last + 1 + len(text[last + 1:]) // 3])  # a third of the last row
    _, report = cd.load_openacc(path)
    (file_report,) = report.file_reports
    assert file_report.truncated.startswith("line 686: ")
    assert "ends mid-row" in file_report.truncated
    assert file_report.rows == 679  # 700 - 20 removed - the cut row
    assert "TRUNCATED last row, line 686" in file_report.summary()
    assert "1 file(s) with a truncated last row" in report.summary()
    assert report.kept == 8  # 680 rows: no window reaches the cut row
    # NaN written as text is a missing value, counted and reported
    rows = cd.write_openacc_fixture(tmp_path / "whole.csv").read_text().splitlines()
    cells = rows[6 + 150].split(",")
    cells[1] = "NaN"  # Speed2 in window 1 of chain 2-6
    rows[6 + 150] = ",".join(cells)
    nan_path = tmp_path / "nan" / "nan.csv"
    nan_path.parent.mkdir()
    nan_path.write_text("\n".join(rows) + "\n")
    _, report = cd.load_openacc(nan_path)
    assert report.file_reports[0].nan_cells == 1 and not report.file_reports[0].truncated
    assert report.dropped["missing_values"] == 2 and report.kept == 7
    lines = report.lines()
    assert lines[0].startswith("data: openacc:") and "1 NaN cells read as missing" in lines[1]
    assert "nan.csv: 680 rows, kept 7 of 12 windows" in lines[1], lines
    assert report.as_dict()["file_reports"][0]["nan_cells"] == 1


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
    with pytest.raises(ValueError, match=r"no episode survives: n\.csv: no 5-car chain"):
        cd.load_openacc(no_chain)
    with pytest.raises(ValueError, match="no such file or folder"):
        cd.load_openacc(tmp_path / "absent")
    with pytest.raises(ValueError, match="no episode survives"):  # via the env, named
        envs_jax.make("car_following", data=f"openacc:{no_chain}")
    bad_acc = _write(tmp_path / "a.csv", [*head[:3], "ACC,on", head[4], "Time,Speed2", "0,1"])
    with pytest.raises(ValueError, match=r"a\.csv: line 4: ACC: expected 0 .* got 'on'"):
        cd.load_openacc(bad_acc)
    twice = _write(tmp_path / "d.csv", [*head, "Time,Speed2,Speed2", "0,1,1"])
    with pytest.raises(ValueError, match=r"d\.csv: line 6: column 'Speed2' appears twice"):
        cd.load_openacc(twice)
    # a folder holding an OpenACC file and another CSV: the other file is named
    folder = tmp_path / "mixed"
    folder.mkdir()
    cd.write_openacc_fixture(folder / "good.csv")
    _write(folder / "other.csv", ["time,speed", "0,1"])
    with pytest.raises(ValueError, match=r"other\.csv: line 1: expected the header key 'Date'"):
        cd.load_openacc(folder)


@pytest.mark.skipif(not SHARED_OPENACC.is_dir(), reason="shared OpenACC data not present")
def test_openacc_shared_zalazone_data():
    eps, report = cd.load_openacc(SHARED_OPENACC)
    assert len(report.files) == 3 and report.kept == len(eps) > 50
    assert report.kept + sum(report.dropped.values()) == report.windows
    assert report.dropped["missing_values"] > 0  # the files' known 100-200-row gaps
    x, v, _ = _split(eps)
    assert (x[..., :-1] - x[..., 1:]).min() > 0.0 and v.min() >= 0.0
    # chain 2-6 of the handling runs is complete under the right reading (IVS2..IVS5)
    assert "handling_part22.csv: vehicles 2-6" in report.chains


@pytest.mark.skipif(not SHARED_DATA.is_dir(), reason="shared OpenACC data not present")
def test_openacc_shared_files_obey_physics_and_the_wrong_pairing_does_not():
    """Physics, not a document: over every shared file (human and ACC), d(gap)/dt moves
    with the speed difference of the SAME two cars. The raw columns say so before any
    window is kept (IVS_i with Speed_i - Speed_{i+1}), and not with the car in front."""
    right, wrong = [], []
    for path in sorted(SHARED_DATA.glob("*/*.csv")):
        t = cd.read_openacc_csv(path)
        for i, ivs in t.spacing.items():
            rate = np.diff(ivs) / 0.1
            for pair, into in (((i, i + 1), right), ((i - 1, i), wrong)):
                if all(k in t.speed for k in pair):
                    dv = t.speed[pair[0]] - t.speed[pair[1]]
                    into.append(np.column_stack([rate, 0.5 * (dv[1:] + dv[:-1])]))
    for pooled, ok in ((np.concatenate(right), True), (np.concatenate(wrong), False)):
        pooled = pooled[np.all(np.isfinite(pooled), axis=1)]
        corr = np.corrcoef(pooled.T)[0, 1]
        assert (corr > 0.7) == ok, corr
    eps, report = cd.load_openacc(SHARED_DATA / "openacc-zalazone-acc")
    assert len(report.files) == 2 and all(report.episode_acc) and len(eps) > 0
    for folder in ("openacc-zalazone-human", "openacc-zalazone-acc"):
        stats = cd.load_openacc(SHARED_DATA / folder)[1].kinematics
        assert stats["corr"] >= 0.8 and stats["rms"] <= 0.6, (folder, stats)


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
    for bad in ("generate", "openacc:", "mat:", "csv:x.csv", 3):
        with pytest.raises(ValueError, match=r"data: expected one of \['generated', "):
            cd.load_episodes(bad)
    with pytest.raises(ValueError, match=r"driving: 'human' selects OpenACC files"):
        cd.load_episodes("generated", driving="human")


def test_bad_data_in_a_sweep_fails_before_compiling_and_loses_nothing(tmp_path, capsys):
    """A sweep on an unreadable data folder, even with --overwrite, stops with one line
    naming the file, and leaves the results and checkpoints already in --out alone."""
    import yaml

    from corerl_jax import sweep

    bad = tmp_path / "data"
    bad.mkdir()
    _write(bad / "run1.csv", ["Date,1", "Vehicle_order,A", "Number_of_vehicles,6", "ACC,2",
                              "Distance_setting,", "Time,Speed2", "0,1"])
    cfg = {"algo": "ddpg", "env": {"name": "car_following",
                                   "params": {"data": f"openacc:{bad}"}},
           "prior": {"kind": "bang_bang", "options": {}},
           "sweep": {"seeds": 1, "lams": [0], "adaptive": False, "episodes": 2,
                     "chunk_episodes": 2}}
    config = tmp_path / "cf.yaml"
    config.write_text(yaml.safe_dump(cfg))
    out = tmp_path / "out"
    (out / "checkpoints" / "3").mkdir(parents=True)
    (out / "results.csv").write_text("earlier results\n")
    code = sweep.main([str(config), "--out", str(out), "--overwrite", "--no-progress"])
    err = capsys.readouterr()
    assert code == 2 and "compiled" not in err.out
    assert "run1.csv: line 4: ACC: expected 0 (human driving) or 1" in err.err
    assert (out / "checkpoints" / "3").is_dir()
    assert (out / "results.csv").read_text() == "earlier results\n"


def test_a_sweep_prints_the_data_report_first_and_keeps_it_in_meta(tmp_path):
    """The report of a folder with a truncated file: logged before anything compiles
    (``prepare`` compiles nothing) and stored in meta.json's ``data_report``."""
    import json

    from corerl_jax import config as config_lib
    from corerl_jax import sweep
    from corerl_jax.sweep import outputs, runner

    data = tmp_path / "data"
    data.mkdir()
    path = cd.write_openacc_fixture(data / "cut.csv")
    text = path.read_text()
    path.write_text(text[: len(text) - 40])  # the last row cut mid-row
    cfg = config_lib.from_dict({
        "algo": "ddpg", "env": {"name": "car_following", "params": {"data": f"openacc:{data}"}},
        "prior": {"kind": "bang_bang"},
        "sweep": {"seeds": 1, "lams": [0], "adaptive": False, "episodes": 2,
                  "chunk_episodes": 2},
        "ddpg": {"hidden": [8, 8], "buffer_size": 500, "batch_size": 8}})
    logs = []
    sw = sweep.prepare(cfg, log=logs.append)
    assert logs.pop(0).startswith("setup: the car_following env")  # what is being built
    assert logs[0].startswith(f"data: openacc:{data}: kept 8 of 12 windows (time_gap 2,")
    assert "1 file(s) with a truncated last row" in logs[0]
    assert logs[1].startswith("  cut.csv: 679 rows, kept 8 of 12 windows")
    assert "TRUNCATED last row, line 686" in logs[1]
    assert logs[2].startswith("grid: ")  # the report comes first
    out = runner.SweepOutput(cfg, sw.plan.variants, {}, 0.0, 1.0, 0, 1, np.zeros((1, 1)),
                             data_report=runner.data_report(sw.env))
    meta = json.loads(json.dumps(outputs.meta(out), default=outputs._plain))
    (file_report,) = meta["data_report"]["file_reports"]
    assert file_report["truncated"].startswith("line 686: ") and file_report["kept"] == 8
    assert meta["data_report"]["dropped"]["time_gap"] == 2


def test_data_path_or_the_environment_names_the_files_of_a_config(tmp_path, monkeypatch):
    monkeypatch.delenv(cd.OPENACC_ENV, raising=False)
    assert cd.data_source("openacc", str(tmp_path)) == f"openacc:{tmp_path}"
    assert cd.data_source("mat", "x.mat") == "mat:x.mat"
    assert cd.data_source("generated") == "generated"
    with pytest.raises(ValueError, match=f"data_path or {cd.OPENACC_ENV}"):
        cd.data_source("openacc")
    with pytest.raises(ValueError, match="only for data: openacc or data: mat"):
        cd.data_source("openacc:elsewhere", str(tmp_path))
    monkeypatch.setenv(cd.OPENACC_ENV, str(tmp_path))
    assert cd.data_source("openacc") == f"openacc:{tmp_path}"
    assert cd.data_source("openacc", "given") == "openacc:given"  # the config's path wins
    cd.write_openacc_fixture(tmp_path / "fixture.csv")
    env = envs_jax.make("car_following", data="openacc")
    assert env.n_data_episodes > 0 and env.data_report.source == f"openacc:{tmp_path}"
