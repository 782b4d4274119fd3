"""The car-following traffic generator: a simulated 8-car human platoon, cut into episodes.

A JAX simulation of an 8-car human platoon (optimal velocity model with range policy and
reaction delay behind a stochastic leader), cut into the four overlapping 5-car chains
and 10 s windows, as the paper cut its 8-car experiment. Its episodes pass the same
kinematic check as recorded data (:mod:`envs_jax.car_data.checks`).

Sources of the generator's model (see docs/car_following.md): Bando et al. (1995),
"Dynamical model of traffic congestion and numerical simulation", Phys. Rev. E 51, 1035
(OVM); Bando et al. (1998), "Analysis of optimal velocity model with explicit delay",
Phys. Rev. E 58, 5429 (delay); Cui, Seibold, Stern, Work (2017), "Stabilizing traffic
flow via a single autonomous vehicle: possibilities and limitations", IEEE IV (range
policy and the values h_st 5 m, h_go 35 m, v_max 30 m/s, alpha 0.6, beta 0.9); Stern et
al. (2018), "Dissipation of stop-and-go waves via control of autonomous vehicles: field
experiments", Transp. Res. C 89 (same model fitted to a human ring-road platoon);
Treiber, Kesting, Helbing (2006), "Delays, inaccuracies and anticipation in microscopic
traffic models", Physica A 360, 71 (reaction time with anticipation).
"""

from __future__ import annotations

import dataclasses
import functools
import math

import jax
import jax.numpy as jnp
import numpy as np

from envs_jax.car_data.layout import (
    ACCEL_COLUMNS,
    EPISODE_ROWS,
    N_CARS,
    N_COLUMNS,
    POSITION_COLUMNS,
    SAMPLE_DT,
    SPEED_COLUMNS,
)


@dataclasses.dataclass(frozen=True)
class GeneratorSettings:
    """Settings of :func:`generate_episodes` (defaults: 8 platoons x 60 windows x 4 chains).

    Driver model (each follower ``i``, reaction time ``tau_i``, optimal velocity ``V_i``)::

        a_i(t) = alpha_i (V_i(h~_i) - v_i(t)) + beta_i (v_{i-1}(t - tau_i) - v_i(t))
        h~_i = h_i(t - tau_i) + tau_i (v_{i-1}(t - tau_i) - v_i(t - tau_i))
        V(h) = v_max/2 (1 - cos(pi (h - h_st)/(h_go - h_st))) on [h_st, h_go], 0 below,
               v_max above (the range policy of Cui et al. 2017)

    (the front car seen ``tau_i`` late, the gap extrapolated over ``tau_i``: the
    anticipation of Treiber, Kesting, Helbing 2006, :func:`anticipated_view`), then,
    undelayed, an emergency brake (a project addition, not part of the OVM: without
    it delayed OVM drivers crash behind a hard-braking leader) to the deceleration
    ``(v_i^2 - v_{i-1}^2) / (2 (h_i - emergency_gap))`` when that exceeds
    ``comfortable_brake``, and the saturation ``[-brake_max, accel_max]``; speeds stay >= 0.
    Each driver's alpha, beta, h_st, h_go, v_max are the nominal value times
    ``U(1 - driver_spread, 1 + driver_spread)``; delays ``U(delay_min_s, delay_max_s)``
    rounded to whole 0.1 s steps.
    """

    n_platoons: int = 8
    n_cars: int = 8  # the paper's experiment: 8 cars, cut into chains 1-5, 2-6, 3-7, 4-8
    duration_s: float = 600.0  # recorded per platoon (60 windows of 10 s)
    burn_in_s: float = 30.0  # simulated first and thrown away (transient of the start)
    dt: float = SAMPLE_DT
    # Optimal velocity model with range policy (Cui et al. 2017, Stern et al. 2018).
    h_stop: float = 5.0  # m, V = 0 below
    h_go: float = 35.0  # m, V = v_max above
    v_max: float = 30.0  # m/s
    alpha: float = 0.6  # 1/s, relaxation to V(h)
    beta: float = 0.9  # 1/s, relative-speed gain
    driver_spread: float = 0.15  # relative, uniform, per driver
    delay_min_s: float = 0.5  # reaction delay (Bando et al. 1998: ~0.1-1 s; humans ~0.5-1)
    delay_max_s: float = 1.0
    accel_max: float = 2.5  # m/s^2
    brake_max: float = 8.0  # m/s^2, emergency braking of a passenger car
    comfortable_brake: float = 3.0  # m/s^2, above this the emergency brake takes over
    emergency_gap: float = 2.0  # m, gap the emergency brake stops at
    # Leader: target-speed segments of U(segment_min_s, segment_max_s) each.
    segment_min_s: float = 10.0
    segment_max_s: float = 40.0
    leader_gain: float = 0.3  # 1/s, a = gain (v_target - v), saturated
    leader_accel_max: float = 1.5  # m/s^2
    leader_brake: float = 2.0  # m/s^2, the leader's usual largest deceleration
    leader_noise: float = 0.15  # m/s^2, std of white noise on the leader's acceleration
    # Sensor noise (std) added to the recorded x, v, a.
    noise_x: float = 0.05  # m, stationary std of the position error
    # Correlation time of the position error (AR(1) along time). GNSS position errors
    # drift slowly; white 5 cm noise would make d(gap)/dt noisier (1 m/s rms) than any
    # recording and fail the kinematic check that recorded data pass (0.1-0.25 m/s).
    noise_x_time_s: float = 2.0  # s
    noise_v: float = 0.05  # m/s
    noise_a: float = 0.1  # m/s^2

    @property
    def steps(self) -> int:
        """Simulated steps per platoon (``(burn_in_s + duration_s) / dt``)."""
        return round((self.burn_in_s + self.duration_s) / self.dt)

    @property
    def burn_in_steps(self) -> int:
        """Steps simulated first and thrown away (``burn_in_s / dt``)."""
        return round(self.burn_in_s / self.dt)

    @property
    def max_delay_steps(self) -> int:
        """Longest reaction delay in steps (``delay_max_s / dt``), the history kept."""
        return round(self.delay_max_s / self.dt)

    @property
    def windows_per_platoon(self) -> int:
        """100-row episodes cut from each platoon's recorded ``duration_s``."""
        return round(self.duration_s / self.dt) // EPISODE_ROWS

    @property
    def n_episodes(self) -> int:
        """Episodes generated: platoons x windows x 5-car chains (``n_cars - 4``)."""
        return self.n_platoons * self.windows_per_platoon * (self.n_cars - N_CARS + 1)


# Leader modes, their probabilities, and ranges of their parameters.
LEADER_MODES = ("cruise", "oscillation", "hard_brake", "stop_and_go")
LEADER_MODE_PROBS = (0.35, 0.3, 0.15, 0.2)


def optimal_velocity(h, h_stop, h_go, v_max):
    """Range-policy optimal velocity ``V(h)`` (m/s) of gaps ``h`` (m); any shape."""
    frac = jnp.clip((h - h_stop) / (h_go - h_stop), 0.0, 1.0)
    return 0.5 * v_max * (1.0 - jnp.cos(jnp.pi * frac))


def equilibrium_gap(v, h_stop, h_go, v_max):
    """Inverse of :func:`optimal_velocity` on ``0 < v < v_max``: the gap whose V is ``v``."""
    frac = jnp.arccos(jnp.clip(1.0 - 2.0 * v / v_max, -1.0, 1.0)) / jnp.pi
    return h_stop + (h_go - h_stop) * frac


def n_leader_segments(s: GeneratorSettings) -> int:
    """Segments drawn per platoon: enough to cover the run with the shortest segments."""
    return math.ceil(s.steps * s.dt / s.segment_min_s) + 1


def leader_target(u: jax.Array, s: GeneratorSettings):
    """The leader's target-speed profile: ``(v_target [T], brake_limit [T])``.

    ``u [10, n_leader_segments(s)]`` are U(0, 1) draws, one row per segment parameter.

    Segments of ``U(segment_min_s, segment_max_s)`` seconds, each one mode of
    :data:`LEADER_MODES`: cruising at ``U(8, 28)`` m/s; a slow oscillation (amplitude
    ``U(1, 5)`` m/s, period ``U(15, 45)`` s); a hard brake (down to ``U(0, 8)`` m/s at up to
    ``U(4, 7)`` m/s^2, held for the first half of the segment, then back to cruising); or
    stop-and-go (a square wave between ``U(0, 3)`` and ``U(8, 14)`` m/s, half period
    ``U(8, 20)`` s). ``brake_limit`` (m/s^2, > 0) is the leader's largest deceleration:
    ``leader_brake`` except in a hard brake.
    """
    T, dt = s.steps, s.dt
    n_seg = u.shape[1]

    def scaled(row, low, high):
        return low + (high - low) * u[row]

    dur = scaled(0, s.segment_min_s, s.segment_max_s)
    ends = jnp.cumsum(dur)
    starts = ends - dur
    cum_probs = jnp.cumsum(jnp.array(LEADER_MODE_PROBS))
    mode = jnp.minimum(jnp.searchsorted(cum_probs, u[1]), len(LEADER_MODES) - 1)
    cruise, amp, period = scaled(2, 8.0, 28.0), scaled(3, 1.0, 5.0), scaled(4, 15.0, 45.0)
    low, high = scaled(5, 0.0, 3.0), scaled(6, 8.0, 14.0)
    brake_to, brake, half = scaled(7, 0.0, 8.0), scaled(8, 4.0, 7.0), scaled(9, 8.0, 20.0)

    t = jnp.arange(T) * dt
    seg = jnp.clip(jnp.searchsorted(ends, t, side="right", method="compare_all"), 0, n_seg - 1)
    tau = t - starts[seg]
    m = mode[seg]
    osc = cruise[seg] + amp[seg] * jnp.sin(2.0 * jnp.pi * tau / period[seg])
    braking = tau < 0.5 * dur[seg]
    hard = jnp.where(braking, brake_to[seg], cruise[seg])
    square = jnp.where(jnp.floor(tau / half[seg]) % 2 == 0, low[seg], high[seg])
    v_target = jnp.select([m == 0, m == 1, m == 2], [cruise[seg], osc, hard], square)
    brake_limit = jnp.where((m == 2) & braking, brake[seg], s.leader_brake)
    return v_target, brake_limit


def _driver_params(u: jax.Array, s: GeneratorSettings):
    """Per-follower parameters from U(0, 1) draws ``u [6, n_cars - 1]``, each ``[n_cars - 1]``:
    alpha, beta, h_st, h_go, v_max, delay (in steps)."""

    def spread(row, nominal):
        return nominal * (1.0 - s.driver_spread + 2.0 * s.driver_spread * u[row])

    delay = s.delay_min_s + (s.delay_max_s - s.delay_min_s) * u[5]
    delay_steps = jnp.clip(jnp.round(delay / s.dt).astype(jnp.int32), 0, s.max_delay_steps)
    return (spread(0, s.alpha), spread(1, s.beta), spread(2, s.h_stop), spread(3, s.h_go),
            spread(4, s.v_max), delay_steps)


def follower_accel(h, v, v_lead, alpha, beta, h_stop, h_go, v_max):
    """OVM with range policy: ``alpha (V(h) - v) + beta (v_lead - v)``; arrays ``[n]``."""
    return alpha * (optimal_velocity(h, h_stop, h_go, v_max) - v) + beta * (v_lead - v)


def anticipated_view(gap_then, v_then, v_front_then, tau):
    """What a driver with reaction time ``tau`` acts on (Treiber, Kesting, Helbing 2006).

    The gap and the front car's speed are perceived ``tau`` late; the driver extrapolates
    the gap over ``tau`` with the perceived relative speed and uses its own current speed.
    Without this anticipation the delayed OVM with alpha 0.6, beta 0.9 and 0.5-1 s delays
    oscillates between its acceleration limits (measured: followers saturated 25-50% of
    the time), unlike recorded drivers. All arrays ``[n]``; returns ``(gap, v_front)``.
    """
    return gap_then + tau * (v_front_then - v_then), v_front_then


def _emergency_brake(a, h, v, v_lead, s: GeneratorSettings):
    """``a`` capped by the deceleration that stops closing in ``emergency_gap`` short."""
    closing = jnp.maximum(v * v - v_lead * v_lead, 0.0)
    needed = closing / (2.0 * jnp.maximum(h - s.emergency_gap, 0.1))
    return jnp.where(needed > s.comfortable_brake, jnp.minimum(a, -needed), a)


def simulate_platoon(u_leader, u_drivers, leader_noise, s: GeneratorSettings):
    """One human platoon, Euler at ``dt``: ``(gaps [T, n-1], speeds [T, n], accels [T, n])``.

    Its randomness comes in as arrays (see :func:`draw_platoon_randomness`): ``u_leader
    [10, n_seg]`` and ``u_drivers [6, n-1]`` uniform, ``leader_noise [T]`` standard normal.

    Row ``t`` holds the state at ``t`` and the acceleration applied over ``[t, t + dt]``
    (``v[t + 1] = v[t] + a[t] dt``, ``gap[t + 1] = gap[t] + (v_lead[t] - v[t]) dt``). The
    burn-in rows are included (the caller drops them). Starts at equilibrium: every car at
    the leader's first target speed, each gap that driver's equilibrium gap.
    """
    v_target, brake_limit = leader_target(u_leader, s)
    alpha, beta, h_st, h_go, v_max, delay = _driver_params(u_drivers, s)
    lead_noise = s.leader_noise * leader_noise
    v0 = jnp.full((s.n_cars,), jnp.clip(v_target[0], 1.0, 0.9 * s.v_max))
    h0 = equilibrium_gap(v0[1:], h_st, h_go, v_max)
    # history[k] = (gap, own speed, speed of the car in front) k steps ago, [D + 1, n-1, 3]
    hist0 = jnp.broadcast_to(jnp.stack([h0, v0[1:], v0[:-1]], axis=-1),
                             (s.max_delay_steps + 1, s.n_cars - 1, 3))
    followers = jnp.arange(s.n_cars - 1)
    tau = delay.astype(jnp.float32) * s.dt

    def step(carry, inputs):
        h, v, hist = carry
        target, brake_lim, noise = inputs
        a_lead = jnp.clip(s.leader_gain * (target - v[0]), -brake_lim, s.leader_accel_max)
        a_lead = a_lead + noise
        seen = hist[delay, followers]  # [n-1, 3], each driver's view tau_i ago
        gap_seen, v_front_seen = anticipated_view(seen[:, 0], seen[:, 1], seen[:, 2], tau)
        a_fol = follower_accel(gap_seen, v[1:], v_front_seen, alpha, beta, h_st, h_go, v_max)
        a_fol = _emergency_brake(a_fol, h, v[1:], v[:-1], s)
        a = jnp.concatenate([a_lead[None], a_fol])
        a = jnp.clip(a, -s.brake_max, s.accel_max)
        v_next = jnp.maximum(v + a * s.dt, 0.0)
        a = (v_next - v) / s.dt  # what was applied once speeds stop at 0
        h_next = h + (v[:-1] - v[1:]) * s.dt
        now = jnp.stack([h_next, v_next[1:], v_next[:-1]], axis=-1)
        hist = jnp.concatenate([now[None], hist[:-1]], axis=0)
        return (h_next, v_next, hist), (h, v, a)

    _, (gaps, speeds, accels) = jax.lax.scan(
        step, (h0, v0, hist0), (v_target, brake_limit, lead_noise))
    return gaps, speeds, accels


def chains_to_episodes(gaps, speeds, accels, dt: float) -> np.ndarray:
    """Cut one platoon's run into 5-car chains and 10 s windows: ``[W * C, 100, 15]``.

    ``gaps [T, n-1]``, ``speeds, accels [T, n]`` (NumPy, ``T`` a multiple of 100). Chains
    are cars ``c .. c+4`` for every ``c`` (overlapping, as the paper's 1-5, 2-6, 3-7,
    4-8); the chain leader's position is integrated from its speed within each window
    (Euler, as the simulation), the others are ``x_{j+1} = x_j - gap_{j+1}``. Plain NumPy
    in float64: reshaping, nothing to compile. Episodes are ordered window-major.
    """
    gaps, speeds, accels = (np.asarray(a, np.float64) for a in (gaps, speeds, accels))
    T, n = speeds.shape
    W = T // EPISODE_ROWS
    v = speeds.reshape(W, EPISODE_ROWS, n)
    a = accels.reshape(W, EPISODE_ROWS, n)
    g = gaps.reshape(W, EPISODE_ROWS, n - 1)
    chains = []
    for c in range(n - N_CARS + 1):
        lead_x = dt * (np.cumsum(v[:, :, c], axis=1) - v[:, :, c])  # [W, 100], 0 at t=0
        x = lead_x[:, :, None] - np.concatenate(
            [np.zeros((W, EPISODE_ROWS, 1)), np.cumsum(g[:, :, c:c + N_CARS - 1], axis=2)],
            axis=2)  # [W, 100, 5]
        cars = np.stack([x, v[:, :, c:c + N_CARS], a[:, :, c:c + N_CARS]], axis=-1)
        chains.append(cars.reshape(W, EPISODE_ROWS, N_COLUMNS))
    return np.stack(chains, axis=1).reshape(-1, EPISODE_ROWS, N_COLUMNS)


def add_sensor_noise(rng: np.random.Generator, episodes: np.ndarray,
                     s: GeneratorSettings) -> np.ndarray:
    """Sensor noise on x, v, a of ``[N, 100, 15]`` episodes.

    Speeds and accelerations get white Gaussian noise; positions a stationary AR(1) error
    of std ``noise_x`` and correlation time ``noise_x_time_s``, as GNSS errors drift.
    Noisy speeds are clipped at 0 and accelerations to ``[-brake_max, accel_max]`` so the
    data stay physical.
    """
    std = np.tile([0.0, s.noise_v, s.noise_a], N_CARS)  # [15]
    noisy = episodes + std * rng.standard_normal(episodes.shape)
    rho = math.exp(-s.dt / s.noise_x_time_s)
    white = rng.standard_normal((episodes.shape[0], episodes.shape[1], N_CARS))
    err = np.empty_like(white)
    err[:, 0] = white[:, 0]
    for t in range(1, err.shape[1]):
        err[:, t] = rho * err[:, t - 1] + math.sqrt(1.0 - rho * rho) * white[:, t]
    noisy[..., list(POSITION_COLUMNS)] += s.noise_x * err
    sp, ac = list(SPEED_COLUMNS), list(ACCEL_COLUMNS)
    noisy[..., sp] = np.maximum(noisy[..., sp], 0.0)
    noisy[..., ac] = np.clip(noisy[..., ac], -s.brake_max, s.accel_max)
    return noisy


def numpy_rng(key: jax.Array) -> np.random.Generator:
    """A NumPy generator seeded by a JAX key's bits (no JAX random kernel to compile).

    Drawing in NumPy and simulating in JAX keeps the generator deterministic in ``key``
    while the compiled program is only the dynamics: each ``jax.random`` call is a
    threefry kernel, and those dominated the compile time.
    """
    return np.random.default_rng(np.asarray(jax.random.key_data(key)).ravel().tolist())


def draw_platoon_randomness(rng: np.random.Generator, s: GeneratorSettings):
    """``(u_leader [P, 10, n_seg], u_drivers [P, 6, n-1], leader_noise [P, T])``, float32."""
    P = s.n_platoons
    return (rng.random((P, 10, n_leader_segments(s)), np.float32),
            rng.random((P, 6, s.n_cars - 1), np.float32),
            rng.standard_normal((P, s.steps), np.float32))


@functools.partial(jax.jit, static_argnums=3)
def _simulate_platoons(u_leader, u_drivers, leader_noise, s: GeneratorSettings):
    gaps, speeds, accels = jax.vmap(simulate_platoon, in_axes=(0, 0, 0, None))(
        u_leader, u_drivers, leader_noise, s)
    rows = slice(s.burn_in_steps, s.burn_in_steps + s.windows_per_platoon * EPISODE_ROWS)
    return gaps[:, rows], speeds[:, rows], accels[:, rows]


def simulate_platoons(key: jax.Array, s: GeneratorSettings):
    """``n_platoons`` independent platoons (vmapped :func:`simulate_platoon`), burn-in cut:
    ``(gaps [P, T', n-1], speeds [P, T', n], accels [P, T', n])`` NumPy, ``T' = 100 W``."""
    rng = numpy_rng(key)
    out = _simulate_platoons(*draw_platoon_randomness(rng, s), s)
    return tuple(np.asarray(a) for a in out)


def generate_episodes(key: jax.Array, settings: GeneratorSettings | None = None,
                      *, with_clean: bool = False):
    """Synthetic human car-following episodes, ``[n_episodes, 100, 15]`` (NumPy float64).

    Deterministic in ``key``: the random draws are NumPy (:func:`numpy_rng`), the
    simulation one jitted, vmapped ``lax.scan``, the cutting into chains and windows NumPy.
    With ``with_clean`` also returns the noise-free episodes (same shape), which satisfy
    the Euler relations of the simulation exactly. :func:`check_episodes` makes the
    env's array of it.
    """
    s = settings or GeneratorSettings()
    if s.n_cars < N_CARS or s.windows_per_platoon < 1 or s.n_platoons < 1:
        raise ValueError(
            f"GeneratorSettings: need n_cars >= {N_CARS}, n_platoons >= 1 and duration_s >="
            f" {EPISODE_ROWS * s.dt} s, got {s.n_cars}, {s.n_platoons}, {s.duration_s}")
    rng = numpy_rng(key)
    gaps, speeds, accels = (np.asarray(a) for a in _simulate_platoons(
        *draw_platoon_randomness(rng, s), s))
    clean = np.concatenate([chains_to_episodes(gaps[p], speeds[p], accels[p], s.dt)
                            for p in range(s.n_platoons)])
    noisy = add_sensor_noise(rng, clean, s)
    return (noisy, clean) if with_clean else noisy
