"""Tracks read from TORCS track XML (a small fixture written here; the real CG Speedway 1
only when TORCS' data is installed) and the SCR car's drivetrain in the JAX racecar."""

import math
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs_jax import racecar as rc
from envs_jax import track as tr

# A TORCS-format track (DOCTYPE with external entities, as TORCS' own files): a 100 m
# straight, a left R50 180-degree turn, a 100 m straight, a left R50 90-degree turn and
# a left spiral from R40 to R60 over 90 degrees (mean radius 50 m): closed, 12 m wide.
FIXTURE = """<?xml version="1.0" encoding="UTF-8"?>
<!DOCTYPE params SYSTEM "../../../../src/libs/tgf/params.dtd" [
<!ENTITY default-surfaces SYSTEM "../../../data/tracks/surfaces.xml">
]>
<params name="test track" type="param" mode="mw">
  <section name="Surfaces">&default-surfaces;</section>
  <section name="Main Track">
    <attnum name="width" unit="m" val="12.0"/>
    <attstr name="surface" val="asphalt"/>
    <section name="Track Segments">
      <section name="start">
        <attstr name="type" val="str"/>
        <attnum name="lg" unit="m" val="100"/>
      </section>
      <section name="hairpin">
        <attstr name="type" val="lft"/>
        <attnum name="radius" unit="m" val="50"/>
        <attnum name="arc" unit="deg" val="180"/>
        <section name="Right Barrier"><attnum name="height" val="1"/></section>
      </section>
      <section name="back">
        <attstr name="type" val="str"/>
        <attnum name="lg" unit="m" val="100"/>
      </section>
      <section name="turn">
        <attstr name="type" val="lft"/>
        <attnum name="radius" unit="m" val="50"/>
        <attnum name="arc" unit="deg" val="90"/>
      </section>
      <section name="spiral">
        <attstr name="type" val="lft"/>
        <attnum name="radius" unit="m" val="40"/>
        <attnum name="end radius" unit="m" val="60"/>
        <attnum name="arc" unit="deg" val="90"/>
      </section>
    </section>
  </section>
</params>
"""


def _write(tmp_path, text=FIXTURE):
    path = tmp_path / "test-track.xml"
    path.write_text(text)
    return str(path)


def test_a_torcs_track_file_gives_its_segments_width_and_a_closed_lap(tmp_path):
    spec, width = tr.parse_torcs_xml(FIXTURE)
    assert width == 12.0
    assert spec == (("straight", 100.0), ("arc", 50.0, 180.0), ("straight", 100.0),
                    ("arc", 50.0, 90.0), ("arc", 50.0, 90.0))
    trk = tr.from_torcs_xml(_write(tmp_path))
    assert float(trk.total_length) == pytest.approx(200.0 + 100.0 * math.pi, rel=1e-6)
    assert float(trk.width) == 12.0
    end_p, _ = tr.centerline(trk, jnp.float32(float(trk.total_length) - 1e-3))
    np.testing.assert_allclose(end_p, [0.0, 0.0], atol=1e-2)
    # a range finder straight ahead from the start sees the far end of the first straight
    # ... and then the hairpin's outer border; to the left it sees the border at 6 m
    d = tr.cast_rays(trk, jnp.zeros(2), jnp.array([math.pi / 2]), 200.0)
    assert float(d[0]) == pytest.approx(6.0, abs=1e-3)
    assert float(tr.from_torcs_xml(_write(tmp_path), width=10.0).width) == 10.0


def test_bad_track_files_are_clear_errors(tmp_path):
    with pytest.raises(ValueError, match="cannot read"):
        tr.from_torcs_xml(str(tmp_path / "missing.xml"))
    with pytest.raises(ValueError, match="not XML"):
        tr.parse_torcs_xml("<params><section")
    with pytest.raises(ValueError, match="no 'Main Track'"):
        tr.parse_torcs_xml("<params/>")
    bad = FIXTURE.replace('val="lft"/>\n        <attnum name="radius" unit="m" val="50"/>\n'
                          '        <attnum name="arc" unit="deg" val="90"/>',
                          'val="bend"/>', 1)
    with pytest.raises(ValueError, match="'turn': type must be str, lft or rgt"):
        tr.parse_torcs_xml(bad)
    with pytest.raises(ValueError, match="'start': attnum 'lg' missing"):
        tr.parse_torcs_xml(FIXTURE.replace('name="lg" unit="m" val="100"', 'name="len"', 1))
    open_lap = FIXTURE.replace('val="180"', 'val="170"')
    with pytest.raises(ValueError, match="do not close"):
        tr.from_torcs_xml(_write(tmp_path, open_lap))


def test_an_installed_torcs_track_is_found_or_named_in_the_error(monkeypatch, tmp_path):
    monkeypatch.setattr(tr, "TORCS_DATA_DIRS", (str(tmp_path / "none"),))
    monkeypatch.delenv("TORCS_DATA_DIR", raising=False)
    with pytest.raises(ValueError, match="install torcs-data or set TORCS_DATA_DIR"):
        tr.by_name("g-track-1")
    with pytest.raises(ValueError, match="install torcs-data"):
        rc.RacecarEnv(track="g-track-1")
    home = tmp_path / "data" / "tracks" / "road" / "g-track-1"
    home.mkdir(parents=True)
    (home / "g-track-1.xml").write_text(FIXTURE)
    monkeypatch.setenv("TORCS_DATA_DIR", str(tmp_path / "data"))
    assert float(tr.by_name("g-track-1").total_length) == pytest.approx(514.159, abs=1e-3)


G_TRACK_1 = next((os.path.join(d, tr.TORCS_TRACKS["g-track-1"]) for d in tr.TORCS_DATA_DIRS
                  if os.path.isfile(os.path.join(d, tr.TORCS_TRACKS["g-track-1"]))), None)


@pytest.mark.skipif(G_TRACK_1 is None, reason="TORCS' data (torcs-data) is not installed")
def test_the_real_cg_speedway_1():
    trk = tr.from_torcs_xml(G_TRACK_1)
    assert float(trk.total_length) == pytest.approx(2057.56, abs=0.05)  # TORCS' length
    assert float(trk.width) == 15.0
    radii = {round(1 / abs(k)) for k in np.asarray(trk.kappa) if k != 0}
    assert radii == {60, 70, 80, 100, 200}  # left R60/R70/R100, right R80/R100/R200


# --- the SCR car ------------------------------------------------------------------------
def test_the_scr_car_drivetrain_numbers():
    p = rc.make_params(**rc.SCR_CAR)
    # 3.0 x 4.5 x (60 / (2 pi 0.3276 m)) / 3.6 rpm per km/h in first gear, by hand
    assert p.rpm_per_kmh[0] == pytest.approx(13.5 * 60 / (2 * math.pi * 0.3276) / 3.6,
                                             abs=0.01)
    np.testing.assert_allclose(p.rpm_per_kmh, [109.31, 69.23, 51.01, 40.08, 32.79, 28.06],
                               atol=0.01)
    assert float(rc.engine_torque(p, jnp.float32(4500.0))) == pytest.approx(377.5)
    assert float(rc.engine_torque(p, jnp.float32(9152.0))) == 0.0  # the limiter
    assert p.dt == 0.021 and p.start_s == -100.0
    env = rc.RacecarEnv(track="short", car="scr")
    assert env.episode_steps == round(150.0 / 0.021) and env.params.redline_rpm == 9152.0
    with pytest.raises(ValueError, match="unknown car"):
        rc.RacecarEnv(car="f1")
    with pytest.raises(ValueError, match="together"):
        rc.make_params(torque_curve_rpm=(0.0, 1000.0))
    with pytest.raises(ValueError, match="increasing"):
        rc.make_params(torque_curve_rpm=(0.0, 0.0), torque_curve_nm=(1.0, 2.0))


def test_the_scr_car_launches_from_rest_at_full_throttle():
    # TORCS measured: 0-50 km/h in 3.4 s and 80 km/h after 8.2 s with the PID prior;
    # at full throttle the JAX car must at least get through first gear quickly
    env = rc.RacecarEnv(track="short", car="scr")
    p, trk = env.params, env.track
    x0 = rc.initial_state(p, 0.0, 0.0, 0.0, 0.0)
    u = jnp.array([0.0, 1.0, 0.0])
    xs = jax.lax.scan(lambda x, _: (rc.dynamics(p, trk, x, u),) * 2, x0, None,
                      round(4.0 / p.dt))[1]
    v = np.asarray(xs[:, rc.VX]) * 3.6
    assert v[round(1.0 / p.dt)] > 15.0 and v[-1] > 60.0
    rpm = np.asarray(xs[:, rc.RPM])
    assert rpm.max() < p.redline_rpm + 1 and rpm[round(1.0 / p.dt)] > 2000.0


def test_the_prior_laps_the_generic_speedway_as_documented():
    from corerl_jax.priors.racecar import prior_laps

    out = prior_laps(rc.RacecarEnv(track="speedway"), laps=1, seconds=80.0)
    assert out["laps"] == [pytest.approx(77.4, abs=0.05)] and not out["terminated"]
    assert out["top_speed_kmh"] == pytest.approx(100.8, abs=0.1)


@pytest.mark.slow
@pytest.mark.skipif(G_TRACK_1 is None, reason="TORCS' data (torcs-data) is not installed")
def test_the_pid_prior_on_the_jax_cg_speedway_1_is_within_5_percent_of_torcs():
    # the real TORCS 1.3.7 SCR server: 96.3 s from the grid, then 90.0-90.8 s flying
    from corerl_jax.priors.racecar import prior_laps

    env = rc.RacecarEnv(track="g-track-1")  # TORCS' track, so TORCS' car
    assert env.params.redline_rpm == 9152.0
    out = prior_laps(env, laps=2, seconds=200.0)
    assert not out["terminated"] and len(out["laps"]) == 2
    assert out["laps"][1] == pytest.approx(90.0, rel=0.05)
    assert out["laps"][0] == pytest.approx(96.3, rel=0.05)
