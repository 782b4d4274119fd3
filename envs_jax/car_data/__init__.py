"""Episode data of the car-following task: ``(N, 100, 15)`` float32 arrays, three sources.

Layout and report: :mod:`~envs_jax.car_data.layout` (car ``c``, quantity ``q`` is column
``3 (c - 1) + {x: 0, v: 1, a: 2}``). Every source goes through
:func:`~envs_jax.car_data.checks.check_episodes` (shape, finiteness, car 4 at x = 0) and is
checked by physics (:mod:`~envs_jax.car_data.checks`: each gap moves with the speed
difference of its own two cars).

Sources, selected by a string (:func:`load_episodes`):

- ``"generated"``: :mod:`~envs_jax.car_data.generator`, a simulated human platoon.
- ``"openacc:PATH"``: :mod:`~envs_jax.car_data.openacc`, OpenACC CSV files (a file or a
  folder), human-driven, ACC or both (``driving``); bad windows dropped and counted.
- ``"mat:PATH"``: :mod:`~envs_jax.car_data.mat`, the paper's ``.mat`` file.
"""

from __future__ import annotations

import os

import jax

from envs_jax.car_data.checks import (
    KINEMATIC_JUMP_MAX,
    KINEMATIC_RMS_MAX,
    check_episodes,
    kinematic_residuals,
    kinematic_stats,
    window_kinematics_ok,
)
from envs_jax.car_data.fixture import write_openacc_fixture
from envs_jax.car_data.generator import GeneratorSettings, generate_episodes, simulate_platoons
from envs_jax.car_data.layout import (
    ACCEL_COLUMNS,
    CONTROLLED_CAR,
    EPISODE_ROWS,
    N_CARS,
    N_COLUMNS,
    POSITION_COLUMNS,
    SAMPLE_DT,
    SPEED_COLUMNS,
    DataReport,
    FileReport,
    column,
)
from envs_jax.car_data.mat import load_mat
from envs_jax.car_data.openacc import DRIVING, DROP_REASONS, load_openacc, read_openacc_csv

DATA_KINDS = ("generated", "openacc:PATH", "mat:PATH", "openacc", "mat")
OPENACC_ENV = "CORERL_JAX_OPENACC_DIR"  # the OpenACC folder of "data: openacc" without a PATH

__all__ = [
    "ACCEL_COLUMNS", "CONTROLLED_CAR", "DATA_KINDS", "DRIVING", "DROP_REASONS",
    "EPISODE_ROWS", "KINEMATIC_JUMP_MAX", "KINEMATIC_RMS_MAX", "N_CARS", "N_COLUMNS",
    "OPENACC_ENV", "POSITION_COLUMNS", "SAMPLE_DT", "SPEED_COLUMNS", "DataReport", "FileReport",
    "GeneratorSettings", "check_episodes", "column", "data_source", "generate_episodes",
    "kinematic_residuals", "kinematic_stats", "load_episodes", "load_mat", "load_openacc",
    "read_openacc_csv", "simulate_platoons", "window_kinematics_ok", "write_openacc_fixture",
]


def data_source(data: str, data_path: str | None = None) -> str:
    """``data`` with its files' PATH filled in: ``"openacc"`` or ``"mat"`` alone take it from
    ``data_path``, else (OpenACC) from ``$CORERL_JAX_OPENACC_DIR``, so that a config names
    no machine's folder; ValueError naming both when neither is set."""
    kind = data if data in ("openacc", "mat") else None
    if data_path is not None and kind is None:
        raise ValueError(f"data_path: only for data: openacc or data: mat (without a PATH),"
                         f" got data {data!r}")
    if kind is None:
        return data
    path = data_path or (os.environ.get(OPENACC_ENV) if kind == "openacc" else None)
    if not path:
        where = f"env.params.data_path or {OPENACC_ENV}" if kind == "openacc" else \
            "env.params.data_path"
        raise ValueError(f"data: {kind} needs its files: set {where} to their folder"
                         " (docs/car_following.md says where to get them)")
    return f"{kind}:{path}"


def load_episodes(data: str = "generated", *, seed: int = 0, driving: str = "both",
                  data_path: str | None = None):
    """``(episodes [N, 100, 15] float32 numpy, DataReport)`` for a data string.

    ``data``: ``"generated"`` (``seed`` picks the synthetic data set), ``"openacc:PATH"``
    or ``"mat:PATH"`` (PATH relative to the working directory or absolute), or
    ``"openacc"`` / ``"mat"`` with the PATH from :func:`data_source`. ``driving``
    (``"human"``, ``"acc"`` or ``"both"``) selects OpenACC files by their ACC flag.
    """
    data = data_source(data, data_path)
    if not isinstance(data, str):
        raise ValueError(f"data: expected one of {list(DATA_KINDS)}, got {data!r}")
    if driving not in DRIVING:
        raise ValueError(f"driving: expected one of {list(DRIVING)}, got {driving!r}")
    kind, _, rest = data.partition(":")
    if driving != "both" and kind != "openacc":
        raise ValueError(f"driving: {driving!r} selects OpenACC files by their ACC flag;"
                         f" data {data!r} has none (use driving: both)")
    if kind == "generated" and not rest:
        eps = check_episodes(generate_episodes(jax.random.PRNGKey(seed)), data)
        return eps, DataReport(f"generated (seed {seed})", (), (), len(eps), len(eps), {},
                               kinematics=kinematic_stats(eps))
    if kind == "openacc" and rest:
        return load_openacc(rest, driving=driving)
    if kind == "mat" and rest:
        return load_mat(rest)
    raise ValueError(f"data: expected one of {list(DATA_KINDS)}, got {data!r}")
