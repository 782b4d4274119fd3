"""The paper's ``.mat`` file (variable ``car_dat``, episodes x 100 x 15) as episodes."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from envs_jax.car_data.checks import check_episodes, kinematic_stats
from envs_jax.car_data.layout import EPISODE_ROWS, N_COLUMNS, DataReport

MAT_VARIABLE = "car_dat"


def load_mat(path: str | Path):
    """Episodes from a ``.mat`` file holding ``car_dat`` (episodes x 100 x 15), and report.

    The episodes are kept as they are (they are the paper's); the report carries their
    pooled kinematic check so that a reader sees whether their gaps and speeds agree.
    """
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
    return episodes, DataReport(source, (str(path),), (), len(episodes), len(episodes), {},
                                kinematics=kinematic_stats(episodes))
