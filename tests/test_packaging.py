"""The installable package: configs by name, the version, the data a config needs.

The wheel itself (built, installed into a fresh venv, run from an empty folder) is
checked by ``.ci/run``; these are the fast checks of the same code from a checkout.
"""

import re
from pathlib import Path

import numpy as np
import pytest

import corerl_jax
from corerl_jax import cli
from corerl_jax import config as config_lib
from corerl_jax import config as configs
from corerl_jax.config import ConfigError
from corerl_jax.runtime import program_cache
from corerl_jax.runtime import version as version_lib

ROOT = Path(__file__).resolve().parents[1]
YAML_NAMES = sorted(p.stem for p in (ROOT / "configs").glob("*.yaml"))


def test_a_name_finds_the_packaged_config_from_any_folder(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert configs.packaged_names() == YAML_NAMES
    by_name = config_lib.load("cartpole_ddpg_cpu")
    assert by_name == config_lib.load(ROOT / "configs" / "cartpole_ddpg_cpu.yaml")
    assert config_lib.load("cartpole_ddpg_cpu.yaml") == by_name


def test_a_path_wins_over_a_packaged_name(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    (tmp_path / "cartpole_ddpg_cpu").write_text("sweep: {episodes: 7}\n")
    assert config_lib.load("cartpole_ddpg_cpu").sweep.episodes == 7
    (tmp_path / "configs").mkdir()
    (tmp_path / "configs" / "cartpole_ddpg_cpu.yaml").write_text("sweep: {episodes: 9}\n")
    assert config_lib.load("configs/cartpole_ddpg_cpu.yaml").sweep.episodes == 9


def test_an_unknown_name_says_where_it_looked(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    with pytest.raises(ConfigError, match=r"not a file, nor one of the \d+ packaged configs"
                                          r".*did you mean .*cartpole_ddpg_cpu"):
        config_lib.load("cartpole_ddpg_cp")


def test_list_configs_names_every_config_with_its_purpose(capsys):
    assert cli.main(["--list-configs"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert [line.split()[0] for line in lines] == YAML_NAMES
    for line in lines:
        purpose = line.split(None, 1)[1]
        assert 10 < len(purpose) < 140 and "\n" not in purpose, line
    assert "[needs data]" in next(x for x in lines if x.startswith("car_following_ddpg_openacc"))


def test_purpose_is_the_first_sentence_outside_parentheses():
    text = "# CPU default (minutes: 2 cores): more\n# and more.\nalgo: ddpg\n# later\n"
    assert configs.purpose(text) == "CPU default (minutes: 2 cores)"
    assert configs.purpose("# One line, no stop\nalgo: ddpg\n") == "One line, no stop"


def test_show_config_prints_the_file_and_what_it_needs(capsys):
    assert cli.main(["--show-config", "cartpole_ddpg_cpu"]) == 0
    out, err = capsys.readouterr()
    assert out == (ROOT / "configs" / "cartpole_ddpg_cpu.yaml").read_text() and err == ""
    assert cli.main(["--show-config", "car_following_ddpg_openacc_cpu"]) == 0
    out, err = capsys.readouterr()
    assert out.startswith("# The car-following study on recorded OpenACC traffic")
    assert "env.params.data_path" in err and configs.OPENACC_ENV in err
    assert cli.main(["--show-config", "no_such_config"]) == 2


def test_data_needs_know_the_built_in_tracks():
    from envs_jax import track

    assert set(configs.BUILT_IN_TRACKS) == set(track.TRACK_NAMES) - set(track.TORCS_TRACKS)
    needs = {n: configs.show_packaged(n)[1] for n in configs.packaged_names()}
    assert sorted(n for n, v in needs.items() if v) == [
        "car_following_ddpg_openacc_cpu", "car_following_sac_openacc_cpu",
        "car_following_td3_openacc_cpu", "racecar_ddpg_torcs"]


def test_a_missing_data_folder_is_refused_in_one_line(tmp_path, monkeypatch, capsys):
    monkeypatch.delenv(configs.OPENACC_ENV, raising=False)
    out = tmp_path / "out"
    assert cli.main(["car_following_ddpg_openacc_cpu", "--out", str(out), "--seeds", "1",
                     "--no-progress"]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "data_path" in err and configs.OPENACC_ENV in err, err
    assert not out.exists()


def test_version_is_the_projects_and_the_cli_prints_it(capsys):
    text = (ROOT / "pyproject.toml").read_text()
    assert corerl_jax.__version__ == re.search(r'^version = "(.+)"', text, re.M).group(1)
    with pytest.raises(SystemExit) as stop:
        cli.main(["--version"])
    assert stop.value.code == 0
    assert capsys.readouterr().out.strip() == f"corerl-jax {corerl_jax.__version__}"
    changelog = (ROOT / "CHANGELOG.md").read_text()
    assert f"## {corerl_jax.__version__}" in changelog


def test_the_version_is_in_the_program_key(monkeypatch, tmp_path):
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path))  # its own installation secret
    args, ctx = (np.zeros(3, np.float32),), {"v": 1}
    key = program_cache.program_key("chunk", args, context=ctx)
    monkeypatch.setattr(version_lib, "__version__", "99.0")
    assert program_cache.program_key("chunk", args, context=ctx) != key
