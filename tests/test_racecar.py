"""The TORCS-like racecar: track geometry, range finders, vehicle model, rules, prior."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs_jax
from corerl_jax.learners import episode_stats
from corerl_jax.learners.rollout import prior_rollout
from corerl_jax.priors.racecar import PIDPrior, make_racecar_prior, pid_action
from envs_jax import racecar as rc
from envs_jax import track as tr

W = tr.SPEEDWAY_WIDTH


@pytest.fixture(scope="module")
def env():
    return envs_jax.make("racecar", max_seconds=85.0)


@pytest.fixture(scope="module")
def speedway():
    return tr.speedway()


def state(p=None, **kw):
    """A hand-built physical state: ``rc.initial_state`` then named entries replaced."""
    p = p or rc.Params()
    x = np.array(rc.initial_state(p, kw.pop("s", 0.0), kw.pop("n", 0.0), kw.pop("xi", 0.0),
                                  kw.pop("speed_kmh", 0.0)))
    names = {"vx": rc.VX, "vy": rc.VY, "r": rc.R, "step": rc.STEP, "frozen": rc.FROZEN}
    for k, v in kw.items():
        x[names[k]] = v
    return jnp.asarray(x, jnp.float32)


# --- track -----------------------------------------------------------------------------
def _assert_closed_and_continuous(speedway):
    L = float(speedway.total_length)
    end_p, end_psi = tr.centerline(speedway, jnp.float32(L - 1e-3))
    start_p, start_psi = tr.centerline(speedway, jnp.float32(0.0))
    np.testing.assert_allclose(end_p, start_p, atol=2e-2)
    assert abs(math.remainder(float(end_psi) - float(start_psi), 2 * math.pi)) < 1e-4
    # position and heading are continuous across every segment boundary
    for s0 in np.asarray(speedway.s0)[1:]:
        p_a, psi_a = tr.centerline(speedway, jnp.float32(s0 - 1e-2))
        p_b, psi_b = tr.centerline(speedway, jnp.float32(s0 + 1e-2))
        assert float(jnp.linalg.norm(p_b - p_a)) == pytest.approx(2e-2, abs=5e-3)
        assert abs(float(psi_b - psi_a)) < 1e-3
    # the lap turns left by 2 pi in all
    k, length = np.asarray(speedway.kappa), np.asarray(speedway.length)
    assert float(np.sum(k * length)) == pytest.approx(2 * math.pi, abs=1e-5)


def test_track_is_closed_continuous_and_about_2km(speedway):
    assert 1950.0 < float(speedway.total_length) < 2150.0
    _assert_closed_and_continuous(speedway)


def test_short_track_is_closed_continuous_and_500_to_700m():
    short = tr.short()
    assert 500.0 < float(short.total_length) < 700.0
    _assert_closed_and_continuous(short)
    # every curve fits the width and is at most as tight as 90 m (the prior's margin)
    k = np.asarray(short.kappa)
    assert np.all(np.abs(k) <= 1 / 90.0 + 1e-9) and np.all(k >= 0)  # left turns only
    assert float(tr.by_name("short").total_length) == float(short.total_length)
    assert float(tr.by_name("speedway").total_length) > 2000.0
    with pytest.raises(ValueError, match="unknown track"):
        tr.by_name("monza")


def test_track_build_rejects_bad_specs():
    with pytest.raises(ValueError, match="does not close"):
        tr.build([("straight", 100.0), ("arc", 50.0, 180.0)], 10.0)
    with pytest.raises(ValueError, match="segment 0"):
        tr.build([("bend", 100.0)], 10.0)
    with pytest.raises(ValueError, match="does not fit"):
        tr.build([("arc", 5.0, 360.0)], 12.0)
    with pytest.raises(ValueError, match="width"):
        tr.build([("arc", 50.0, 360.0)], -1.0)
    circle = tr.build([("arc", 100.0, 360.0)], W)  # a single full arc closes
    assert float(circle.total_length) == pytest.approx(200 * math.pi, rel=1e-6)


# --- range finders ---------------------------------------------------------------------
def test_range_finders_on_a_straight_match_hand_computed_distances(speedway):
    # car at s = 100 on the main straight (along +x), 2 m left of the centre, heading
    # error 0.1 rad: a ray at angle phi from the track direction meets the left border
    # (7.5 - 2 m away) after (7.5 - 2)/sin(phi), the right one after (7.5 + 2)/sin(-phi)
    n, xi = 2.0, 0.1
    pos, yaw = tr.pose(speedway, jnp.float32(100.0), jnp.float32(n), jnp.float32(xi))
    rel = np.deg2rad([45.0, 12.0, -45.0, -19.0])  # counter-clockwise from the car axis
    got = np.asarray(tr.cast_rays(speedway, pos, yaw + jnp.asarray(rel, jnp.float32), 200.0))
    phi = xi + rel
    want = [(W / 2 - n) / np.sin(phi[0]), (W / 2 - n) / np.sin(phi[1]),
            (W / 2 + n) / np.sin(-phi[2]), (W / 2 + n) / np.sin(-phi[3])]
    np.testing.assert_allclose(got, want, rtol=1e-4)
    # the same through the env's observation (TORCS angles: negative to the LEFT)
    p = rc.Params()
    obs = rc.observe(p, speedway, state(p, s=100.0, n=n, xi=xi))
    track_m = np.asarray(obs[rc.OBS_TRACK]) * 200.0
    deg = np.asarray(rc.RANGE_FINDER_DEG)
    i_left, i_right = int(np.argmin(np.abs(deg + 45))), int(np.argmin(np.abs(deg - 45)))
    assert track_m[i_left] == pytest.approx(want[0], rel=1e-4)
    assert track_m[i_right] == pytest.approx(want[2], rel=1e-4)


def test_range_finders_on_an_arc_match_hand_computed_distances():
    # a circle of radius 100 centred at (0, 100): car at the origin heading +x
    circle = tr.build([("arc", 100.0, 360.0)], W)
    o = jnp.zeros(2)
    got = np.asarray(tr.cast_rays(circle, o, jnp.asarray([0.0, math.pi / 2, math.pi / 4]), 200.))
    r_in, r_out = 100.0 - W / 2, 100.0 + W / 2
    forward = math.sqrt(r_out**2 - 100.0**2)  # misses the inner circle, meets the outer
    left = 100.0 - r_in  # straight at the centre: the inner border
    # 45 degrees: |t d - c|^2 = r_in^2 with c = (0, 100), d = (1, 1)/sqrt 2
    b = 100.0 * math.sin(math.pi / 4)
    diag = b - math.sqrt(b**2 - (100.0**2 - r_in**2))
    np.testing.assert_allclose(got, [forward, left, diag], rtol=1e-4)


def test_range_finder_from_a_straight_into_a_partial_arc(speedway):
    # s = 200, 5 m right of the centre, looking ahead: the ray leaves the straight and
    # meets the outer border of the first left arc (radius 150 + 7.5, centre (330, 150))
    pos, yaw = tr.pose(speedway, jnp.float32(200.0), jnp.float32(-5.0), jnp.float32(0.0))
    got = float(tr.cast_rays(speedway, pos, yaw[None], 200.0)[0])
    want = 330.0 + math.sqrt(157.5**2 - 155.0**2) - 200.0
    assert got == pytest.approx(want, rel=1e-4)
    # capped at 200 m when the border is farther away
    pos, yaw = tr.pose(speedway, jnp.float32(50.0), jnp.float32(0.0), jnp.float32(0.0))
    assert float(tr.cast_rays(speedway, pos, yaw[None], 200.0)[0]) == pytest.approx(200.0)


def test_range_finders_are_minus_one_off_the_track(speedway):
    p = rc.Params()
    obs = rc.observe(p, speedway, state(p, s=100.0, n=8.0))
    assert float(obs[rc.OBS_TRACK_POS]) > 1.0
    np.testing.assert_allclose(obs[rc.OBS_TRACK], -1.0 / 200.0)


# --- vehicle model ---------------------------------------------------------------------
def drive(env, x0, action, steps):
    step = jax.jit(lambda x: rc.dynamics(env.params, env.track, x, jnp.asarray(action)))
    xs = [x0]
    for _ in range(steps):
        xs.append(step(xs[-1]))
    return np.stack([np.asarray(x) for x in xs])


def test_the_start_state_is_the_plain_draw_computed_once():
    p = rc.make_params()
    keys = jax.random.split(jax.random.PRNGKey(4), 32)

    def plain(key):
        k1, k2, k3 = jax.random.split(key, 3)
        n = jax.random.uniform(k1, (), minval=-p.init_offset, maxval=p.init_offset)
        xi = jax.random.uniform(k2, (), minval=-p.init_heading, maxval=p.init_heading)
        v = jax.random.uniform(k3, (), minval=0.0, maxval=p.init_speed_kmh)
        return rc.initial_state(p, p.start_s, n, xi, v)

    got = jax.jit(jax.vmap(lambda k: rc.sample_initial_state(p, k)))(keys)
    np.testing.assert_array_equal(got, jax.jit(jax.vmap(plain))(keys))
    assert float(jnp.std(got[:, rc.N])) > 0  # a real draw, not a constant


def test_straight_line_acceleration_is_traction_limited_then_climbs_the_gears(env):
    p = env.params
    xs = drive(env, state(p, s=0.0), [0.0, 1.0, 0.0], 300)  # 6 s full throttle
    v = xs[:, rc.VX]
    assert np.all(np.diff(v) > 0)
    np.testing.assert_allclose(xs[:, [rc.N, rc.XI, rc.VY, rc.R]], 0.0, atol=1e-6)
    # first gear, low speed: the rear tyres' friction limit 0.99 mu F_zr sets the pace
    fz_r = p.mass * p.gravity * p.cg_to_front / (p.cg_to_front + p.cg_to_rear)
    a_trac = (0.99 * p.mu * fz_r - p.rolling_coef * p.mass * p.gravity) / p.mass
    assert (v[25] - v[5]) / (20 * rc.DT) == pytest.approx(a_trac, rel=0.03)
    gears = np.asarray(jax.vmap(lambda u: rc.gear_index(p, u))(jnp.asarray(v)))
    assert gears[0] == 0 and gears[-1] >= 2 and np.all(np.diff(gears) >= 0)
    # the automatic gearbox shifts at 50, 80, 110 km/h: rpm drops at each upshift
    rpm = xs[:, rc.RPM]
    drops = np.nonzero(np.diff(rpm) < -300)[0]
    np.testing.assert_allclose(v[drops + 1] * 3.6, [50.0, 80.0, 110.0], atol=1.5)
    # progress integrates the speed (straight: ds/dt = vx)
    assert xs[-1, rc.S] == pytest.approx(np.sum(0.5 * (v[1:] + v[:-1])) * rc.DT, rel=0.01)


def test_braking_from_100_kmh_stops_at_the_friction_limited_distance(env):
    p = env.params
    xs = drive(env, state(p, s=0.0, speed_kmh=100.0), [0.0, 0.0, 1.0], 250)
    v = xs[:, rc.VX]
    assert v[-1] == 0.0 and np.all(np.diff(v) <= 0)  # stops, never reverses
    fz_f = p.mass * p.gravity * p.cg_to_rear / (p.cg_to_front + p.cg_to_rear)
    fz_r = p.mass * p.gravity - fz_f
    force = (min(p.brake_front * p.brake_force, 0.99 * p.mu * fz_f)
             + min((1 - p.brake_front) * p.brake_force, 0.99 * p.mu * fz_r))
    decel = force / p.mass  # drag and rolling resistance only shorten it
    v0 = 100 / 3.6
    dist = xs[-1, rc.S]
    assert 0.85 * v0**2 / (2 * decel) < dist < v0**2 / (2 * decel)
    assert xs[-1, rc.S] == pytest.approx(xs[-50, rc.S])  # at rest, brake held


@pytest.mark.parametrize("speed", [15.0, 30.0])
def test_steady_state_cornering_matches_the_linear_bicycle_model(speed):
    # at a fixed forward speed and a small steering angle, the lateral/yaw dynamics
    # settle at the linear single-track model's yaw rate v d / (L + K v^2)
    p = rc.Params()
    delta = 0.01

    def body(_, q):
        vy, r = q
        fx_f, fy_f, fx_r, fy_r, _, _ = rc.tyre_forces(p, speed, vy, r, delta, 0.0, 0.0)
        _, dvy, dr = rc.body_accelerations(p, speed, vy, r, delta, fx_f, fy_f, fx_r, fy_r)
        return vy + 1e-3 * dvy, r + 1e-3 * dr

    vy, r = jax.jit(lambda: jax.lax.fori_loop(0, 20000, body, (0.0, 0.0)))()
    L = p.cg_to_front + p.cg_to_rear
    K = rc.understeer_gradient(p)
    assert K > 0  # understeer
    assert float(r) == pytest.approx(speed * delta / (L + K * speed**2), rel=5e-3)
    # and the body slip of the linear model: vy = r (b - a m v^2 / (C_r L))
    vy_lin = float(r) * (p.cg_to_rear - p.cg_to_front * p.mass * speed**2
                         / (p.cornering_rear * L))
    assert float(vy) == pytest.approx(vy_lin, rel=2e-2, abs=1e-4)


def test_lateral_force_saturates_at_the_friction_circle():
    f = rc.lateral_force(1e5, jnp.asarray([1e-4, 0.5, -0.5]), 5000.0)
    np.testing.assert_allclose(f[0], -10.0, rtol=1e-3)  # linear: -C alpha
    np.testing.assert_allclose(f[1:], [-5000.0, 5000.0], rtol=1e-3)


# --- rules -----------------------------------------------------------------------------
def test_reward_is_the_originals_progress_formula():
    p = rc.Params()
    x = state(p, s=10.0, n=1.5, xi=0.1, speed_kmh=72.0, step=5)
    v, tp = 72.0, 1.5 / 7.5
    want = v * math.cos(0.1) - v * abs(math.sin(0.1)) - v * tp
    assert float(rc.reward(p, state(p), x)) == pytest.approx(want, rel=1e-5)
    assert not bool(rc.termination(p, x))


def test_termination_branches():
    p = rc.Params()
    prev = state(p)
    # off the track before the judging starts: no end, reward is the (negative) progress
    early = state(p, n=8.0, speed_kmh=50.0, step=101)
    assert not bool(rc.termination(p, early))
    assert float(rc.reward(p, prev, early)) < 0 and float(rc.reward(p, prev, early)) > -200
    # ... and after it (time_step = 101 > 100): end with reward -200
    late = state(p, n=8.0, speed_kmh=50.0, step=102)
    assert bool(rc.termination(p, late))
    assert float(rc.reward(p, prev, late)) == -200.0
    # negative progress after step 100 ends it, with the progress as reward
    slow = state(p, n=0.0, xi=0.9, speed_kmh=50.0, step=150)
    assert float(rc.progress_reward(p, slow)) < 0 and bool(rc.termination(p, slow))
    assert float(rc.reward(p, prev, slow)) == pytest.approx(float(rc.progress_reward(p, slow)))
    assert not bool(rc.termination(p, state(p, xi=0.9, speed_kmh=50.0, step=50)))
    # facing backwards ends it at any step
    assert bool(rc.termination(p, state(p, xi=1.7, step=3)))


def test_a_terminated_state_is_frozen_and_earns_nothing(env):
    p = env.params
    x = state(p, s=5.0, xi=1.65, speed_kmh=30.0, step=2)
    x1 = rc.dynamics(p, env.track, x, jnp.array([0.0, 1.0, 0.0]))
    assert float(x1[rc.FROZEN]) == 1.0  # still backwards after a step
    x2 = rc.dynamics(p, env.track, x1, jnp.array([1.0, 1.0, 0.0]))
    np.testing.assert_array_equal(x2, x1)
    assert float(rc.reward(p, x1, x2)) == 0.0
    es = env.step(env.reset_to(x), jnp.array([0.0, 1.0, 0.0]))
    assert float(es.done) == 1.0 and float(es.info["truncation"]) == 0.0


def test_lap_time_is_interpolated_at_the_start_line(env):
    p, L = env.params, float(env.track.total_length)
    x = state(p, s=L - 0.3, speed_kmh=90.0, step=1000)
    x1 = rc.dynamics(p, env.track, x, jnp.zeros(3))
    ds = float(x1[rc.S] - x[rc.S])
    st = rc.step_stats(p, env.track, x, x1)
    assert float(st["lap_time"]) == pytest.approx((1000 + 0.3 / ds) * rc.DT, rel=1e-5)
    st_before = rc.step_stats(p, env.track, state(p, s=100.0, speed_kmh=90.0), x)
    assert float(st_before["lap_time"]) == math.inf
    acc = episode_stats.update(env, episode_stats.init(env), st_before, jnp.array(True))
    assert math.isnan(float(episode_stats.finalize(acc)["lap_time"]))


def test_observation_layout_and_prior_window_shift(env):
    p = env.params
    x0 = state(p, s=50.0, n=1.5, speed_kmh=60.0)
    es0 = env.reset_to(x0)
    assert es0.obs.shape == (rc.OBS_SIZE,) == (39,)
    np.testing.assert_allclose(es0.obs[rc.OBS_TP_HIST], 0.2, rtol=1e-6)  # padded
    assert float(es0.obs[rc.OBS_SPEED_X]) == pytest.approx(60.0 / 300.0, rel=1e-6)
    es1 = env.step(es0, jnp.array([0.5, 0.5, 0.0]))
    es2 = env.step(es1, jnp.array([0.5, 0.5, 0.0]))
    # newest window entries are the previous observations' trackPos and rpm/1e4
    assert float(es2.obs[rc.OBS_TP_HIST][0]) == pytest.approx(float(es1.obs[rc.OBS_TRACK_POS]))
    assert float(es2.obs[rc.OBS_TP_HIST][1]) == pytest.approx(float(es0.obs[rc.OBS_TRACK_POS]))
    assert float(es2.obs[rc.OBS_RPM_HIST][0]) == pytest.approx(float(es1.obs[rc.OBS_RPM]))
    assert float(es1.obs[rc.OBS_SPEED_Z]) == 0.0
    wheels = np.asarray(es1.obs[rc.OBS_WHEELS]) * 100.0  # rad/s, about v / r_wheel
    np.testing.assert_allclose(wheels, float(es1.pipeline_state[rc.VX]) / p.wheel_radius,
                               rtol=0.1)


def test_make_and_options_are_validated():
    env = envs_jax.make("racecar", max_seconds=10, mu=1.0)
    assert env.episode_steps == 500 and env.params.mu == 1.0
    assert envs_jax.make("racecar").episode_steps == 7500  # the paper's 150 s
    for bad, match in [({"grip": 1.0}, "unknown parameter"), ({"mu": -1.0}, "'mu'"),
                       ({"max_seconds": 0.0}, "max_seconds"),
                       ({"shift_kmh": (50, 40, 110, 140, 170)}, "'shift_kmh'"),
                       ({"substeps": 0}, "'substeps'"), ({"mu": "x"}, "'mu'")]:
        with pytest.raises(ValueError, match=match):
            envs_jax.make("racecar", **bad)
    with pytest.raises(ValueError, match="unknown track"):
        envs_jax.make("racecar", track="monza")
    short = envs_jax.make("racecar", track="short", max_seconds=30)
    assert short.track_name == "short" and env.track_name == "speedway"
    assert float(short.track.total_length) < 700.0 < float(env.track.total_length)
    x = env.sample_initial_state(jax.random.PRNGKey(3))
    assert x.shape == (rc.STATE_SIZE,) and float(x[rc.S]) == 0.0
    assert abs(float(x[rc.N])) <= env.params.init_offset


# --- prior -----------------------------------------------------------------------------
def test_pid_prior_matches_hand_computed_action_and_validates():
    prior = make_racecar_prior()
    obs = np.zeros(rc.OBS_SIZE, np.float32)
    obs[rc.OBS_TP_HIST] = [0.1, 0.102, 0.1, 0.1, 0.1]
    obs[rc.OBS_RPM_HIST] = [0.40, 0.401, 0.40, 0.40, 0.40]
    obs[rc.OBS_TRACK_POS] = 0.9  # the current values are not used (one-step lag)
    steer = 0.97 * -0.1 + 0.05 * -(0.502) + 49.98 * 0.002
    accel = 3.97 * 0.06 + 0.01 * (5 * 0.46 - 2.001) + 48.79 * 0.001
    np.testing.assert_allclose(prior(jnp.asarray(obs)), [steer, accel, 0.0], atol=1e-5)
    # clipping, jit with the prior as an argument, vmap over observations
    obs[rc.OBS_TP_HIST] = [0.5, 0.6, 0.5, 0.5, 0.5]
    batch = jnp.stack([jnp.asarray(obs), -jnp.asarray(obs)])
    out = jax.jit(jax.vmap(pid_action, in_axes=(None, 0)))(prior, batch)
    assert out.shape == (2, 3) and float(out[0, 0]) == 1.0 and float(out[1, 1]) == 1.0
    assert isinstance(prior, PIDPrior)
    with pytest.raises(ValueError, match="unknown kind"):
        make_racecar_prior("lqr")
    with pytest.raises(ValueError, match="unknown option"):
        make_racecar_prior(steer_kq=1.0)
    with pytest.raises(ValueError, match="shape"):
        prior(jnp.zeros(29))


def test_prior_completes_a_lap_on_the_track(env):
    # the learners' own prior rollout, from a perturbed start
    prior = make_racecar_prior()
    x0 = state(env.params, n=0.8, xi=-0.04)
    ret, stats = jax.jit(lambda x: prior_rollout(env, prior, x, env.action_low,
                                                 env.action_high))(x0)
    stats = episode_stats.finalize(stats)
    lap = float(stats["lap_time"])
    assert 70.0 < lap < 85.0, lap
    assert float(stats["off_track_steps"]) == 0.0
    assert 95.0 < float(stats["top_speed_kmh"]) < 110.0
    assert float(stats["progress_m"]) > float(env.track.total_length)
    assert float(ret) > 0


def test_prior_laps_the_short_track_in_about_27_s():
    # the CPU config's setting: 30 s episodes on the short track time the prior's lap
    env = envs_jax.make("racecar", track="short", max_seconds=30.0)
    prior = make_racecar_prior()
    x0 = jax.vmap(env.sample_initial_state)(jax.random.split(jax.random.PRNGKey(1), 4))
    x0 = x0.at[:, rc.N].set(jnp.array([-1.0, -0.3, 0.4, 1.0]))
    rollout = jax.jit(jax.vmap(lambda x: prior_rollout(env, prior, x, env.action_low,
                                                       env.action_high)))
    ret, stats = rollout(x0)
    stats = episode_stats.finalize(stats)
    laps = np.asarray(stats["lap_time"])
    assert np.all((laps > 25.0) & (laps < 29.5)), laps  # the lap is timed, inside 30 s
    np.testing.assert_array_equal(stats["off_track_steps"], 0.0)
    assert np.all(np.asarray(stats["progress_m"]) > float(env.track.total_length))
    assert np.all(np.asarray(ret) > 0)
