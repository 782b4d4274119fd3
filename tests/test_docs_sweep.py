"""docs/sweep.md and the README say what the code does: every flag, every exit code, how
often results.csv is rewritten, and the README's own-system config runs as it stands, in
CPU-sized minutes (the whole run carries the ``cli`` marker)."""

from __future__ import annotations

import csv
import re
from pathlib import Path

import pytest
import yaml

from corerl_jax import cli
from corerl_jax import config as config_lib
from corerl_jax.sweep import live

ROOT = Path(__file__).resolve().parents[1]
SWEEP_MD = (ROOT / "docs/sweep.md").read_text()
README = (ROOT / "README.md").read_text()


def _usage_block() -> str:
    options = SWEEP_MD.split("## Options", 1)[1]
    return re.search(r"```\n(python -m corerl_jax\.sweep .*?)```", options, re.S).group(1)


def test_the_usage_block_lists_every_flag_of_the_parser():
    flags = {f for a in cli.build_parser()._actions for f in a.option_strings} - {"-h", "--help"}
    listed = set(re.findall(r"--[a-z][a-z-]*", _usage_block()))
    assert listed == flags, (f"docs/sweep.md's usage lacks {sorted(flags - listed)}; names"
                             f" unknown {sorted(listed - flags)}")


def test_the_exit_code_table_lists_every_exit_code_of_main():
    table = SWEEP_MD.split("| exit code | when |", 1)[1].split("\n\n", 1)[0]
    codes = re.findall(r"^\| ([^|]+?) \|", table, re.M)
    assert codes == ["0", "2", "3", "4", "128 + signal"]
    assert cli.DISK_ERROR == 4
    doc = " ".join(cli.main.__doc__.split())
    for code in ("0:", "2:", "3:", "4:", "128 + the signal's number"):
        assert code in doc, code  # the docstring of the code that returns them


def test_the_docs_state_the_rate_limit_of_the_results_csv_rewrite():
    share = f"at most {100 / live.REWRITE_BUDGET:g} % of the time"
    readme, sweep_md = " ".join(README.split()), " ".join(SWEEP_MD.split())
    assert "rewritten after every chunk" not in readme
    assert share in readme and "episodes in `results.csv`" in readme
    assert share in sweep_md
    assert f"the next waits until {live.REWRITE_BUDGET} t have passed" in sweep_md
    assert "the episodes `results.csv` holds (`episodes_done`)" in sweep_md


def _readme_own_system_yaml() -> str:
    """The README's own-system config, its ``mypkg.pendulum`` being tests/byo_system.py."""
    section = README.split("## Bring your own system", 1)[1].split("\n## ", 1)[0]
    text = re.search(r"```yaml\n(.*?)```", section, re.S).group(1)
    assert text.count("mypkg.pendulum:") == 2
    return text.replace("mypkg.pendulum:", "tests.byo_system:")


@pytest.fixture
def _repo_on_path(monkeypatch):
    monkeypatch.syspath_prepend(str(ROOT))  # as `python -m corerl_jax.sweep` from the repo


def test_the_readmes_own_system_config_is_cpu_sized(_repo_on_path):
    cfg = config_lib.from_dict(yaml.safe_load(_readme_own_system_yaml()))
    s, learner = cfg.sweep, cfg.learner
    runs = (len(s.lams) + s.adaptive) * s.seeds
    steps = runs * s.episodes * 40  # TorquePendulum.episode_steps
    # the paper's sizes (400-300 networks, 1e6 buffer, 1500 episodes) took hours on 2 cores
    assert max(learner.hidden) <= 64 and learner.buffer_size <= 100_000
    assert steps <= 500_000, steps  # well under a minute of steps at ~10k steps/s


@pytest.mark.cli
def test_the_readmes_own_system_config_runs_as_it_stands(tmp_path, _repo_on_path):
    from corerl_jax import sweep as sweep_lib

    path = tmp_path / "my_config.yaml"
    path.write_text(_readme_own_system_yaml())
    out = tmp_path / "mine"
    assert sweep_lib.main([str(path), "--out", str(out), "--no-progress", "--no-figures"]) == 0
    with open(out / "results.csv") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 16 * 200  # the README's count: 16 runs of 200 episodes
