"""docs/sweep.md and the README say what the code does: every flag, every exit code, how
often results.csv is rewritten."""

from __future__ import annotations

import re
from pathlib import Path

from corerl_jax import cli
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


def test_the_readme_states_the_rate_limit_of_the_results_csv_rewrite():
    text = " ".join(README.split())
    assert "rewritten after every chunk" not in text
    share = 100 / live.REWRITE_BUDGET
    assert f"at most {share:g} % of the time" in text
    assert f"the next waits until {live.REWRITE_BUDGET} t have passed" in text
    assert "`progress.json` after every chunk (chunks done, the episodes `results.csv` holds" \
        in text
