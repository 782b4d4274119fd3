"""Configs by name: the YAML files of the repository's ``configs/``, shipped in the wheel.

``cartpole_ddpg_cpu`` (with or without ``.yaml``) names a packaged config, so that an
installed package runs from any folder; a path that exists always wins over a name. The
wheel carries the files as ``corerl_jax/config_files/`` (copied there at build time,
setup.py); a checkout or an editable install reads the repository's ``configs/``. This
module imports no jax.
"""

from __future__ import annotations

import importlib.resources
import os
from pathlib import Path

import yaml

from corerl_jax.fields import ConfigError

PACKAGED_DIR = "config_files"  # inside the installed package (setup.py copies configs/ there)
OPENACC_ENV = "CORERL_JAX_OPENACC_DIR"  # envs_jax.car_data reads it; named here for messages
BUILT_IN_TRACKS = ("speedway", "short")  # envs_jax.track.TRACK_NAMES less the TORCS ones


def config_dir() -> Path:
    """The folder of the packaged configs: the wheel's copy, else the checkout's configs/."""
    packaged = importlib.resources.files("corerl_jax") / PACKAGED_DIR
    if packaged.is_dir():
        return Path(str(packaged))
    return Path(__file__).resolve().parents[1] / "configs"


def names() -> list[str]:
    """Every packaged config's name, sorted (empty when no folder is found)."""
    folder = config_dir()
    return sorted(p.stem for p in folder.glob("*.yaml")) if folder.is_dir() else []


def find(config: str | os.PathLike) -> Path:
    """The file of ``config``: an existing path as it is, else the packaged config of that
    name; a ``ConfigError`` naming both places when neither holds it."""
    path = Path(config)
    if path.is_file():
        return path
    name = path.name.removesuffix(".yaml")
    if path.name == str(config) and name in names():  # a bare name, no folder part
        return config_dir() / f"{name}.yaml"
    known = names()
    close = [n for n in known if name and (name in n or n in name)][:5]
    hint = f"; did you mean {', '.join(close)}?" if close else ""
    raise ConfigError(f"config file not found: {config} (not a file, nor one of the"
                      f" {len(known)} packaged configs: corerl-sweep --list-configs){hint}")


def purpose(text: str) -> str:
    """The one-line purpose of a config: the first sentence of its opening comment.

    The sentence ends at the first ``: ``, ``; `` or ``. `` outside parentheses, so that
    "CPU default of the car-following study (minutes on 2 cores): ..." gives the part
    before the colon.
    """
    lines = []
    for line in text.splitlines():
        if not line.startswith("#"):
            break
        lines.append(line.lstrip("#").strip())
    para = " ".join(lines).strip()
    depth = 0
    for i, ch in enumerate(para):
        depth += {"(": 1, ")": -1}.get(ch, 0)
        if depth == 0 and ch in ":;." and para[i + 1:i + 2] in (" ", ""):
            return para[:i]
    return para


def data_needs(data: dict) -> list[str]:
    """What a config (its YAML mapping) needs from outside the package: one line each.

    Car-following traffic recorded in OpenACC or ``.mat`` files, and TORCS tracks read
    from TORCS' own data; a sweep refuses in one line when they are missing.
    """
    env = data.get("env") or {}
    params = env.get("params") or {}
    needs = []
    kind = str(params.get("data", "generated")).partition(":")[0]
    if env.get("name") == "car_following" and kind in ("openacc", "mat"):
        needs.append(f"recorded traffic ({kind} files): set env.params.data_path, or"
                     f" {OPENACC_ENV} for OpenACC, to their folder (docs/car_following.md)")
    track = params.get("track")
    if env.get("name") == "racecar" and track is not None and track not in BUILT_IN_TRACKS:
        needs.append(f"the TORCS track {track}: install torcs-data or set TORCS_DATA_DIR"
                     " (docs/torcs.md)")
    return needs


def listing() -> str:
    """``corerl-sweep --list-configs``: one line per packaged config, name and purpose."""
    rows = []
    for name in names():
        text = (config_dir() / f"{name}.yaml").read_text()
        mark = " [needs data]" if data_needs(yaml.safe_load(text) or {}) else ""
        rows.append((name, purpose(text) + mark))
    width = max((len(n) for n, _ in rows), default=0)
    return "".join(f"{n:<{width}}  {p}\n" for n, p in rows)


def show(config: str) -> tuple[str, list[str]]:
    """``--show-config``: the config's text, unchanged (to copy and edit), and its needs."""
    text = find(config).read_text()
    return text, data_needs(yaml.safe_load(text) or {})
