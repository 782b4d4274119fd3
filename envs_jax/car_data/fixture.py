"""A small synthetic OpenACC CSV, written from vehicle POSITIONS, for tests and examples.

The writer does not share the loader's reading of the columns: it places each vehicle on a
road (front-bumper positions from a simulated platoon, vehicle lengths of its own), writes
E/N from those positions and each ``IVS_i`` as the bumper-to-bumper gap it measures
between vehicle ``i`` and vehicle ``i + 1`` behind it. A loader that pairs a gap with the
wrong cars then disagrees with the file's own positions and speeds.
"""

from __future__ import annotations

import csv
from pathlib import Path

import jax
import numpy as np

from envs_jax.car_data.generator import GeneratorSettings, simulate_platoons
from envs_jax.car_data.layout import SAMPLE_DT

FIXTURE_ROAD_HEADING = 0.6  # rad from East: a straight road, not along an axis


def vehicle_length(i: int) -> float:
    """The fixture's length of vehicle ``i`` (m): 4.3 to 5.1, different per vehicle."""
    return 4.3 + 0.2 * (i % 5)


def _table(first: int, n_vehicles: int, seed: int, no_columns, no_ivs):
    """``(header, table [n, columns])`` of vehicles ``first .. first + n_vehicles - 1``."""
    s = GeneratorSettings(n_platoons=1, n_cars=n_vehicles, duration_s=70.0, burn_in_s=20.0)
    gaps, speeds, _ = simulate_platoons(jax.random.PRNGKey(seed), s)
    gaps, speeds = gaps[0].astype(np.float64), speeds[0].astype(np.float64)
    n = speeds.shape[0]  # 700
    vehicles = list(range(first, first + n_vehicles))
    # front bumpers along the road: the leader integrates its speed (Euler, as simulated),
    # each follower is one gap and the front vehicle's length behind
    front = np.empty((n, n_vehicles))
    front[:, 0] = 1000.0 + SAMPLE_DT * np.cumsum(speeds[:, 0])
    for k in range(1, n_vehicles):
        front[:, k] = front[:, k - 1] - vehicle_length(vehicles[k - 1]) - gaps[:, k - 1]
    east, north = np.cos(FIXTURE_ROAD_HEADING) * front, np.sin(FIXTURE_ROAD_HEADING) * front
    with_cols = [i for i in vehicles if i not in no_columns]
    header = ["Time"]
    for i in with_cols:
        header += [f"{q}{i}" for q in ("Speed", "E", "N", "Lon", "Lat", "Alt")]
    ivs_of = [i for i in with_cols[:-1] if i + 1 in with_cols and i not in no_ivs]
    header += [f"IVS{i}" for i in ivs_of]
    table = np.full((n, len(header)), np.nan)
    table[:, 0] = 100.0 + SAMPLE_DT * np.arange(n)
    for i in with_cols:
        k = vehicles.index(i)
        c = header.index(f"Speed{i}")
        table[:, c:c + 6] = np.column_stack([speeds[:, k], east[:, k], north[:, k],
                                             np.full((n, 3), (16.85, 46.89, 228.0))])
    for i in ivs_of:  # measured from the positions: the gap behind vehicle i
        k = vehicles.index(i)
        dist = np.hypot(east[:, k] - east[:, k + 1], north[:, k] - north[:, k + 1])
        table[:, header.index(f"IVS{i}")] = dist - vehicle_length(i)
    return header, table


def write_openacc_fixture(path: str | Path, *, seed: int = 0, first_vehicle: int = 2,
                          n_vehicles: int = 6, no_columns=(), no_ivs=(), acc: bool = False,
                          distance_setting: str = "", defects: bool = True) -> Path:
    """Write a small synthetic OpenACC CSV and return ``path``.

    Vehicles ``first_vehicle .. first_vehicle + n_vehicles - 1`` (default 2..7: the leader,
    vehicle 1, has no columns, like the human-driven ZalaZone files); ``no_columns``
    vehicles get no column at all, ``no_ivs`` vehicles no ``IVS`` column (their gap must
    come from E/N). 700 rows at 10 Hz. With ``defects`` (default vehicles only), 20 rows
    are removed after row 249 and two cells are spoiled, each in one window (rows of the
    written table): an empty ``Speed2`` at row 50 (window 0 of chain 2-6) and
    ``IVS6 = -0.3`` at row 400 (window 4 of chain 3-7). Then chains 2-6 and 3-7 have 6 full
    windows each: 2 ``time_gap``, 1 ``missing_values``, 1 ``negative_spacing``, 8 kept.
    """
    header, table = _table(first_vehicle, n_vehicles, seed, set(no_columns), set(no_ivs))
    if defects:
        table[50, header.index("Speed2")] = np.nan
        table[420, header.index("IVS6")] = -0.3
        table = np.delete(table, np.arange(250, 270), axis=0)
    path = Path(path)
    order = [f"SYNTHETIC_{i}" for i in range(1, first_vehicle + n_vehicles)]
    with path.open("w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["Date", 9, 10, 2019])
        w.writerow(["Vehicle_order", *order, ""])
        w.writerow(["Number_of_vehicles", len(order)])
        w.writerow(["ACC", int(acc)])
        w.writerow(["Distance_setting", distance_setting])
        w.writerow(header)
        for row in table:
            w.writerow(["" if np.isnan(x) else repr(float(x)) for x in row])
    return path
