"""Episode data of the car-following task: ``(N, 100, 15)`` float32 arrays, three sources.

Layout (the original's ``car_dat``, CORE-RL ``car/ddpg/car_dat.py``): episode ``n``,
sample ``t`` (10 Hz, 100 samples = 10 s), then five cars in chain order (car 1 leads)
with three numbers each::

    [x1, v1, a1, x2, v2, a2, x3, v3, a3, x4, v4, a4, x5, v5, a5]

``x`` position along the road (m), ``v`` speed (m/s), ``a`` acceleration (m/s^2).
Column of car ``c`` (1-based) and quantity ``q`` is ``3 (c - 1) + {x: 0, v: 1, a: 2}``.
Vehicles are points: the headway ``x_{c-1} - x_c`` is the bumper-to-bumper gap.
Every source goes through :func:`check_episodes`, which also shifts the positions of each
episode so that car 4 (the learner's car) starts at 0: float32 then keeps millimetres
whatever the distance driven before the episode.

Sources, selected by a string (:func:`load_episodes`):

- ``"generated"``: a JAX simulation of an 8-car human platoon (optimal velocity model
  with range policy and reaction delay behind a stochastic leader), cut into the four
  overlapping 5-car chains and 10 s windows, as the paper cut its 8-car experiment.
- ``"openacc:PATH"``: OpenACC CSV files (a file or a folder of them), e.g. the ZalaZone
  human-driving runs; bad windows are rejected and counted (:class:`DataReport`).
- ``"mat:PATH"``: the paper's ``.mat`` file, variable ``car_dat``, episodes x 100 x 15.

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

import csv
import dataclasses
import functools
import math
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

EPISODE_ROWS = 100  # samples per episode (10 s at 10 Hz)
N_CARS = 5
N_COLUMNS = 3 * N_CARS
SAMPLE_DT = 0.1  # s
CONTROLLED_CAR = 4  # the learner drives car 4 (1-based)
_QUANTITY = {"x": 0, "v": 1, "a": 2}


def column(car: int, quantity: str) -> int:
    """Column of ``quantity`` ("x", "v" or "a") of ``car`` (1..5) in the 15-number row."""
    if not 1 <= car <= N_CARS or quantity not in _QUANTITY:
        raise ValueError(f"column: car must be 1..{N_CARS} and quantity one of x, v, a")
    return 3 * (car - 1) + _QUANTITY[quantity]


POSITION_COLUMNS = tuple(column(c, "x") for c in range(1, N_CARS + 1))
SPEED_COLUMNS = tuple(column(c, "v") for c in range(1, N_CARS + 1))
ACCEL_COLUMNS = tuple(column(c, "a") for c in range(1, N_CARS + 1))


@dataclasses.dataclass(frozen=True)
class DataReport:
    """What a source produced: how many 10 s windows were examined, kept and dropped.

    Attributes:
      source: the data string (``"generated"``, ``"openacc:PATH"``, ``"mat:PATH"``).
      files: files read (empty for the generator).
      chains: the 5-car chains used, e.g. ``("handling_part22.csv: vehicles 2-6", ...)``.
      windows: candidate (chain, window) pairs examined.
      kept: episodes in the returned array.
      dropped: reason -> number of windows dropped for it (each window counted once, for
        the first reason in :data:`DROP_REASONS` order).
    """

    source: str
    files: tuple[str, ...] = ()
    chains: tuple[str, ...] = ()
    windows: int = 0
    kept: int = 0
    dropped: dict = dataclasses.field(default_factory=dict)

    def summary(self) -> str:
        """One line for logs: ``openacc:...: kept 120 of 150 windows (time_gap 10, ...)``."""
        why = ", ".join(f"{k} {v}" for k, v in self.dropped.items() if v) or "none dropped"
        return f"{self.source}: kept {self.kept} of {self.windows} windows ({why})"

    def as_dict(self) -> dict:
        """The report as a plain dict (``dataclasses.asdict``), e.g. for JSON."""
        return dataclasses.asdict(self)


# =====================================================================================
# Checks shared by every source
# =====================================================================================
def check_episodes(episodes, source: str) -> np.ndarray:
    """Validated float32 ``[N, 100, 15]`` episodes, positions relative to car 4 at t = 0.

    Raises ``ValueError`` naming ``source`` for a wrong shape, non-finite values or no
    episode at all. The shift is done in float64 before the cast to float32.
    """
    arr = np.asarray(episodes, dtype=np.float64)
    if arr.ndim != 3 or arr.shape[1:] != (EPISODE_ROWS, N_COLUMNS):
        raise ValueError(
            f"{source}: episodes must have shape (N, {EPISODE_ROWS}, {N_COLUMNS})"
            f" (x, v, a of cars 1..5 per 10 Hz sample), got {arr.shape}"
        )
    if arr.shape[0] == 0:
        raise ValueError(f"{source}: no episode")
    if not np.all(np.isfinite(arr)):
        bad = np.argwhere(~np.isfinite(arr))[0]
        raise ValueError(f"{source}: non-finite value at episode {bad[0]}, row {bad[1]},"
                         f" column {bad[2]}")
    origin = arr[:, :1, column(CONTROLLED_CAR, "x")]  # [N, 1]
    arr[:, :, list(POSITION_COLUMNS)] -= origin[:, :, None]
    return arr.astype(np.float32)


# =====================================================================================
# Source 1: the generator (OVM with range policy and delay, JAX)
# =====================================================================================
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
    noise_x: float = 0.05  # m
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
    """Gaussian noise on x, v, a of ``[N, 100, 15]`` episodes; noisy speeds clipped at 0 and
    accelerations to ``[-brake_max, accel_max]`` so the data stay physical."""
    std = np.tile([s.noise_x, s.noise_v, s.noise_a], N_CARS)  # [15]
    noisy = episodes + std * rng.standard_normal(episodes.shape)
    sp, ac = list(SPEED_COLUMNS), list(ACCEL_COLUMNS)
    noisy[..., sp] = np.maximum(noisy[..., sp], 0.0)
    noisy[..., ac] = np.clip(noisy[..., ac], -s.brake_max, s.accel_max)
    return noisy


def numpy_rng(key: jax.Array) -> np.random.Generator:
    """A NumPy generator seeded by a JAX key's bits (no JAX random kernel to compile).

    Drawing in NumPy and simulating in JAX keeps the generator deterministic in ``key``
    while the compiled program is only the dynamics: each ``jax.random`` call is a
    threefry kernel, and those dominated the compile time (measured ~1 s each here).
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


# =====================================================================================
# Source 2: OpenACC CSV files
# =====================================================================================
OPENACC_HEADER_KEYS = ("Date", "Vehicle_order", "Number_of_vehicles", "ACC", "Distance_setting")
DROP_REASONS = ("time_gap", "missing_values", "negative_spacing", "outlier")
# Outlier limits (see docs/car_following.md): a window is dropped when any is exceeded.
MAX_SPEED = 60.0  # m/s
MAX_ABS_ACCEL = 10.0  # m/s^2, from differences of the recorded speed
MAX_SPACING = 250.0  # m, not car following any more
MAX_SPACING_JUMP = 1.5  # m per sample beyond what the speeds explain (GNSS jump)
TIME_TOLERANCE = 0.2  # relative deviation of a sample interval from the median


@dataclasses.dataclass(frozen=True)
class OpenAccTable:
    """One OpenACC file: ``time [n]``; ``speed`` and ``spacing`` map vehicle -> ``[n]``."""

    path: str
    time: np.ndarray
    speed: dict
    spacing: dict  # IVS_i: bumper-to-bumper gap between vehicle i and vehicle i - 1


def read_openacc_csv(path: str | Path) -> OpenAccTable:
    """Parse an OpenACC CSV (five header lines, then the table; empty cells -> NaN)."""
    path = Path(path)
    try:
        with path.open(newline="") as f:
            rows = list(csv.reader(f))
    except OSError as e:
        raise ValueError(f"{path}: cannot read ({e.strerror or e})") from None
    if len(rows) < 7:
        raise ValueError(f"{path}: too short for an OpenACC file (5 header lines + table)")
    for i, key in enumerate(OPENACC_HEADER_KEYS):
        if not rows[i] or rows[i][0].strip() != key:
            raise ValueError(f"{path}: line {i + 1}: expected the header key {key!r},"
                             f" got {(rows[i] or [''])[0]!r}")
    header = [h.strip() for h in rows[5]]
    if not header or header[0] != "Time":
        raise ValueError(f"{path}: line 6: expected the table header starting with 'Time'")
    width = len(header)
    values = np.full((len(rows) - 6, width), np.nan)
    for r, row in enumerate(rows[6:]):
        if len(row) > width:
            raise ValueError(f"{path}: line {r + 7}: {len(row)} fields, header has {width}")
        for c, cell in enumerate(row):
            cell = cell.strip()
            if cell:
                try:
                    values[r, c] = float(cell)
                except ValueError:
                    raise ValueError(f"{path}: line {r + 7}, column {header[c]!r}: not a"
                                     f" number: {cell!r}") from None
    speed, spacing = {}, {}
    for c, name in enumerate(header[1:], start=1):
        for prefix, into in (("Speed", speed), ("IVS", spacing)):
            if name.startswith(prefix) and name[len(prefix):].isdigit():
                into[int(name[len(prefix):])] = values[:, c]
    if not speed:
        raise ValueError(f"{path}: no Speed<i> column")
    return OpenAccTable(str(path), values[:, 0], speed, spacing)


def openacc_chains(table: OpenAccTable) -> list[tuple[int, ...]]:
    """Runs of 5 consecutive vehicles with speed and spacing columns (leader's IVS unused)."""
    out = []
    for first in sorted(table.speed):
        cars = tuple(range(first, first + N_CARS))
        if all(c in table.speed for c in cars) and all(c in table.spacing for c in cars[1:]):
            out.append(cars)
    return out


def resample_10hz(table: OpenAccTable) -> tuple[np.ndarray, dict, dict, np.ndarray]:
    """The table on a 0.1 s grid: ``(time [m], speed, spacing, jump [m - 1])``.

    ``jump[k]`` is True when samples ``k`` and ``k + 1`` are not one 0.1 s apart in the
    recording (a time gap). A file already at 10 Hz is returned as it is (its sample
    intervals checked); otherwise columns are linearly interpolated onto the grid and
    grid intervals that fall in a recording gap are marked (NaN cells propagate).
    """
    t = table.time
    if not np.all(np.isfinite(t)):
        bad = int(np.argmax(~np.isfinite(t)))
        raise ValueError(f"{table.path}: column 'Time': not a number at data row {bad + 1}")
    dts = np.diff(t)
    if np.any(dts <= 0):
        raise ValueError(f"{table.path}: column 'Time' is not increasing")
    median = float(np.median(dts))
    if abs(median - SAMPLE_DT) <= TIME_TOLERANCE * SAMPLE_DT:
        jump = np.abs(dts - SAMPLE_DT) > TIME_TOLERANCE * SAMPLE_DT
        return t, table.speed, table.spacing, jump
    grid = t[0] + SAMPLE_DT * np.arange(int(np.floor((t[-1] - t[0]) / SAMPLE_DT)) + 1)
    seg = np.clip(np.searchsorted(t, grid, side="right") - 1, 0, len(t) - 2)
    in_gap = dts[seg] > (1.0 + TIME_TOLERANCE) * median
    jump = in_gap[:-1] | in_gap[1:]

    def interp(col):
        return np.interp(grid, t, col)

    return (grid, {k: interp(v) for k, v in table.speed.items()},
            {k: interp(v) for k, v in table.spacing.items()}, jump)


def _window_verdict(v: np.ndarray, ivs: np.ndarray, jump: np.ndarray) -> str:
    """Reason to drop one window (``""``: keep). ``v [100, 5]``, ``ivs [100, 4]``, ``jump [99]``."""
    if np.any(jump):
        return "time_gap"
    if not (np.all(np.isfinite(v)) and np.all(np.isfinite(ivs))):
        return "missing_values"
    if np.any(ivs <= 0.0):
        return "negative_spacing"
    accel = np.diff(v, axis=0) / SAMPLE_DT
    explained = (v[:-1, :-1] - v[:-1, 1:]) * SAMPLE_DT  # d(gap) from the speeds, [99, 4]
    if (np.any(v < 0) or np.any(v > MAX_SPEED) or np.any(np.abs(accel) > MAX_ABS_ACCEL)
            or np.any(ivs > MAX_SPACING)
            or np.any(np.abs(np.diff(ivs, axis=0) - explained) > MAX_SPACING_JUMP)):
        return "outlier"
    return ""


def window_to_episode(v: np.ndarray, ivs: np.ndarray) -> np.ndarray:
    """One kept window as an episode ``[100, 15]`` (float64).

    ``v [100, 5]`` speeds, ``ivs [100, 4]`` spacings of cars 2..5 to the car in front.
    The chain leader's position is the trapezoidal integral of its speed (0 at t = 0),
    the others ``x_j = x_{j-1} - IVS_j``; accelerations are central differences of the
    speeds (one-sided at the ends, ``np.gradient``).
    """
    x1 = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:, 0] + v[:-1, 0]) * SAMPLE_DT)])
    xs = np.column_stack([x1, x1[:, None] - np.cumsum(ivs, axis=1)])  # [100, 5]
    a = np.gradient(v, SAMPLE_DT, axis=0)
    return np.stack([xs, v, a], axis=-1).reshape(EPISODE_ROWS, N_COLUMNS)


def openacc_windows(table: OpenAccTable, stride: int = EPISODE_ROWS):
    """``(episodes [K, 100, 15], chain labels, dropped counts, windows examined)`` of a file."""
    _, speed, spacing, jump = resample_10hz(table)
    n = len(next(iter(speed.values())))
    name = Path(table.path).name
    episodes, labels = [], []
    dropped = dict.fromkeys(DROP_REASONS, 0)
    examined = 0
    for cars in openacc_chains(table):
        labels.append(f"{name}: vehicles {cars[0]}-{cars[-1]}")
        v_all = np.column_stack([speed[c] for c in cars])
        ivs_all = np.column_stack([spacing[c] for c in cars[1:]])
        for start in range(0, n - EPISODE_ROWS + 1, stride):
            rows = slice(start, start + EPISODE_ROWS)
            examined += 1
            why = _window_verdict(v_all[rows], ivs_all[rows], jump[start:start + EPISODE_ROWS - 1])
            if why:
                dropped[why] += 1
            else:
                episodes.append(window_to_episode(v_all[rows], ivs_all[rows]))
    arr = np.stack(episodes) if episodes else np.zeros((0, EPISODE_ROWS, N_COLUMNS))
    return arr, labels, dropped, examined


def load_openacc(path: str | Path, *, stride: int = EPISODE_ROWS):
    """Episodes from an OpenACC CSV file or every ``*.csv`` in a folder, and the report.

    Windows of 100 samples start every ``stride`` samples in each 5-car chain; windows
    with a time gap, a missing value, a spacing <= 0 or an outlier (limits above) are
    dropped and counted. Raises ``ValueError`` for a missing path, a malformed file (named
    with the line/column) or when no episode survives.
    """
    path = Path(path)
    source = f"openacc:{path}"
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.suffix.lower() == ".csv")
        if not files:
            raise ValueError(f"{source}: no .csv file in the folder")
    elif path.is_file():
        files = [path]
    else:
        raise ValueError(f"{source}: no such file or folder")
    all_eps, labels, dropped, examined = [], [], dict.fromkeys(DROP_REASONS, 0), 0
    for f in files:
        eps, lab, drop, n = openacc_windows(read_openacc_csv(f), stride)
        all_eps.append(eps)
        labels += lab
        examined += n
        for k, v in drop.items():
            dropped[k] += v
    episodes = np.concatenate(all_eps)
    report = DataReport(source, tuple(str(f) for f in files), tuple(labels), examined,
                        len(episodes), dropped)
    if len(episodes) == 0:
        chains = "no 5-car chain with speed and spacing columns" if not labels else \
            f"all {examined} windows dropped ({report.summary()})"
        raise ValueError(f"{source}: no episode survives: {chains}")
    return check_episodes(episodes, source), report


def write_openacc_fixture(path: str | Path, *, seed: int = 0) -> Path:
    """Write a small synthetic OpenACC CSV (made by the generator) with known defects.

    Vehicles 2..7 have columns (vehicle 1, the leader, has none, like the real files),
    so the chains are 2-6 and 3-7; 700 rows at 10 Hz minus 20 removed = 680 rows, i.e.
    6 full windows per chain (the last 80 rows make none), 12 in all. Defects, each in
    one window (row numbers of the written table):

    - a time gap: 20 rows removed after row 249 (window 2, both chains -> 2 ``time_gap``);
    - an empty ``Speed2`` cell at row 50 (window 0, chain 2-6 -> 1 ``missing_values``);
    - ``IVS7 = -0.3`` at row 400 (window 4, chain 3-7 only -> 1 ``negative_spacing``).

    So 8 windows are kept. Returns ``path``.
    """
    s = GeneratorSettings(n_platoons=1, n_cars=7, duration_s=70.0, burn_in_s=20.0)
    gaps, speeds, _ = simulate_platoons(jax.random.PRNGKey(seed), s)
    gaps, speeds = gaps[0].astype(np.float64), speeds[0].astype(np.float64)
    n = speeds.shape[0]  # 700
    time = 100.0 + SAMPLE_DT * np.arange(n)
    vehicles = range(2, 8)  # simulated cars 1..6 (0-based) are OpenACC vehicles 2..7
    header = ["Time"]
    for i in vehicles:
        header += [f"{q}{i}" for q in ("Speed", "E", "N", "Lon", "Lat", "Alt")]
    header += [f"IVS{i}" for i in vehicles]
    table = np.full((n, len(header)), np.nan)
    table[:, 0] = time
    lead_x = SAMPLE_DT * np.cumsum(speeds[:, 0])
    x = np.column_stack([lead_x, lead_x[:, None] - np.cumsum(gaps, axis=1)])  # [n, 7]
    for k, i in enumerate(vehicles):
        c = 1 + 6 * k
        table[:, c] = speeds[:, i - 1]
        table[:, c + 1] = x[:, i - 1]  # a straight road along East
        table[:, c + 2:c + 6] = (0.0, 16.85, 46.89, 228.0)
        table[:, 1 + 6 * len(vehicles) + k] = gaps[:, i - 2]
    table[50, header.index("Speed2")] = np.nan
    table[420, header.index("IVS7")] = -0.3
    table = np.delete(table, np.arange(250, 270), axis=0)
    path = Path(path)
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["Date", 9, 10, 2019])
        w.writerow(["Vehicle_order", *[f"SYNTHETIC_{i}" for i in range(1, 8)], ""])
        w.writerow(["Number_of_vehicles", 7])
        w.writerow(["ACC", 0])
        w.writerow(["Distance_setting", ""])
        w.writerow(header)
        for row in table:
            w.writerow(["" if np.isnan(x) else repr(float(x)) for x in row])
    return path


# =====================================================================================
# Source 3: the paper's .mat file
# =====================================================================================
MAT_VARIABLE = "car_dat"


def load_mat(path: str | Path):
    """Episodes from a ``.mat`` file holding ``car_dat`` (episodes x 100 x 15), and report."""
    import scipy.io

    path = Path(path)
    source = f"mat:{path}"
    if not path.is_file():
        raise ValueError(f"{source}: no such file")
    try:
        contents = scipy.io.loadmat(path)
    except (ValueError, OSError, NotImplementedError) as e:
        raise ValueError(f"{source}: not a readable .mat file ({e})") from None
    if MAT_VARIABLE not in contents:
        found = sorted(k for k in contents if not k.startswith("__"))
        raise ValueError(f"{source}: no variable {MAT_VARIABLE!r}; found {found}")
    arr = np.squeeze(np.asarray(contents[MAT_VARIABLE]))
    if arr.shape == (EPISODE_ROWS, N_COLUMNS):  # a single episode squeezed to 2-D
        arr = arr[None]
    if not np.issubdtype(arr.dtype, np.number):
        raise ValueError(f"{source}: {MAT_VARIABLE!r} must be numeric, got {arr.dtype}")
    episodes = check_episodes(arr, f"{source}: variable {MAT_VARIABLE!r}")
    return episodes, DataReport(source, (str(path),), (), len(episodes), len(episodes), {})


# =====================================================================================
# Selection by string
# =====================================================================================
DATA_KINDS = ("generated", "openacc:PATH", "mat:PATH")


def load_episodes(data: str = "generated", *, seed: int = 0):
    """``(episodes [N, 100, 15] float32 numpy, DataReport)`` for a data string.

    ``data``: ``"generated"`` (``seed`` picks the synthetic data set), ``"openacc:PATH"``
    or ``"mat:PATH"`` (PATH relative to the working directory or absolute).
    """
    if not isinstance(data, str):
        raise ValueError(f"data: expected one of {list(DATA_KINDS)}, got {data!r}")
    kind, _, rest = data.partition(":")
    if kind == "generated" and not rest:
        eps = check_episodes(generate_episodes(jax.random.PRNGKey(seed)), data)
        return eps, DataReport(f"generated (seed {seed})", (), (), len(eps), len(eps), {})
    if kind == "openacc" and rest:
        return load_openacc(rest)
    if kind == "mat" and rest:
        return load_mat(rest)
    raise ValueError(f"data: expected one of {list(DATA_KINDS)}, got {data!r}")
