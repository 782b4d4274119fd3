"""The README's generated tables agree with the reports and bench.json (docs/make_tables.py)."""

from __future__ import annotations

import dataclasses
import importlib.util
import re
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
spec = importlib.util.spec_from_file_location("make_tables", ROOT / "docs" / "make_tables.py")
make_tables = importlib.util.module_from_spec(spec)
sys.modules.setdefault("make_tables", make_tables)  # dataclasses look their module up
spec.loader.exec_module(make_tables)


def test_readme_and_performance_tables_are_up_to_date():
    assert make_tables.main(["--check"]) == 0, "run: python docs/make_tables.py"


def test_readme_has_both_tables_filled():
    text = (ROOT / "README.md").read_text()
    for name in ("results-table", "performance-table"):
        body = re.search(rf"<!-- {name}\b[^>]*-->\n(.*?)<!-- /{name} -->", text, re.S)
        assert body and body.group(1).count("\n|") >= 3, name
    assert len(text.splitlines()) <= 250


def test_a_drifted_number_is_caught():
    readme = ROOT / "README.md"
    text = readme.read_text()
    drifted = text.replace("λ = 2: +84 ± 20", "λ = 2: +85 ± 20", 1)
    assert drifted != text
    bench = make_tables.json.loads(make_tables.BENCH.read_text())
    blocks = make_tables.blocks_for(readme, bench, make_tables.REPORTS)
    assert make_tables.render(drifted, blocks) == text  # regenerating restores it


def test_cartpole_row_matches_the_reports_own_answers():
    """The row is parsed from the per-variant table; the report states the same in words."""
    report = (make_tables.REPORTS / "cartpole_ddpg.md").read_text()
    best = re.search(r"λ = (\S+) has the best final mean improvement \(([-\d.]+)\)", report)
    rank = re.search(r"rank (\d+) of (\d+) variants", report)
    study = next(s for s in make_tables.STUDIES if s.report == "cartpole_ddpg.md")
    _, best_text, adaptive, std, command = make_tables.study_row(study, make_tables.REPORTS)
    assert best_text.startswith(f"λ = {best.group(1)}: +{round(float(best.group(2)))} ±")
    assert adaptive.endswith(f"({rank.group(1)} of {rank.group(2)})")
    assert std.endswith(", monotone")
    assert "`python benchmarks/studies/reproduce_cartpole_ddpg.py`" in command


def test_every_study_has_a_command_found_in_its_report():
    for study in make_tables.STUDIES:
        row = make_tables.study_row(study, make_tables.REPORTS)
        assert row[-1].startswith("`python "), row


def test_bench_new_schema_spread_and_command():
    bench = {"command": "python benchmarks/speed/run.py --quick --repeat 3",
             "speedup_vs_sb3": 50.0, "speedup_vs_sb3_spread": [45.0, 55.5],
             "fraction_of_limit": 0.8, "machine": {"cores": 2, "cpu": "Test CPU"}}
    rows = make_tables.bench_rows(bench)
    assert [r[1:3] for r in rows] == [["50.0×", "45.0× – 55.5×"], ["80.0 %", "–"]]
    text = make_tables.perf_table(bench)
    assert "`python benchmarks/speed/run.py --quick --repeat 3`" in text
    assert "2-core Test CPU" in text


def test_a_section_measured_again_says_so_with_its_command_and_load():
    bench = {"command": "python benchmarks/speed/run.py --quick", "speedup_vs_rejax_td3": 2.5,
             "machine": {"cores": 2, "cpu": "Test CPU"},
             "section_runs": {"same": {"command": "python benchmarks/speed/run.py --quick"
                                                  " --only same",
                                       "machine": "2027-01-02 10:00 UTC; Test CPU",
                                       "load_average_start": [9.5, 1, 1],
                                       "load_average_end": [12.25, 1, 1]}}}
    text = make_tables.perf_table(bench, when=True)
    assert ("The rows of `speedup_vs_rejax_td3`, `speedup_vs_rejax_td3_updates`,"
            " `speedup_vs_rejax_sac`, `speedup_vs_sbx_td3`"
            " were measured again by `python benchmarks/speed/run.py --quick --only same`,"
            " 2027-01-02 10:00 UTC, 1-minute load 9.5 at its start and 12.2 at its end.") in text
    readme = make_tables.perf_table(bench)  # the README's: no date, no load
    assert ("measured again by `python benchmarks/speed/run.py --quick --only same` (its"
            " machine and load: docs/performance.md).") in readme
    assert "load 9.5" not in readme and "2027" not in readme


def test_bench_old_schema_falls_back_and_missing_keys_are_left_out():
    bench = {"mode": "quick", "sections": {"env": {"env_speedup_vs_numpy": 54.4}}}
    rows = make_tables.bench_rows(bench)
    assert [r[-1] for r in rows] == ["`env_speedup_vs_numpy`"]
    assert make_tables.bench_command(bench) == "python benchmarks/speed/run.py --quick"
    assert make_tables.bench_rows({}) == []


@pytest.mark.parametrize(("text", "want"), [("83.88 ± 19.82", (83.88, "± 20")),
                                            ("-1.10e+05 ± 7938.2", (-1.1e5, "± 7 938")),
                                            ("39.40 [26.80, 52.00]", (39.4, "[27, 52]")),
                                            ("– ± – (0 seeds)", (None, "")),
                                            ("**78.6 ± 58.7**", (78.6, "± 59"))])
def test_cell_parsing(text, want):
    assert make_tables.cell(text) == want


def test_the_rules_column_ranks_each_rule_and_says_what_is_not_run(tmp_path):
    """Each rule's rank from its study's section of lambda_rules.md, the best fixed λ's in
    brackets, the report linked; a study the report lists as not run says so; one that is
    neither there nor listed is an error, not a silent dash."""
    head = "| variant | final improvement [95 % interval] | rank |\n|---|---:|---:|\n"
    (tmp_path / "lambda_rules.md").write_text(
        "# x\n\n## task A\n\n" + head + "| lam=0 | -5 [-6, -4] | 4 of 4 |\n"
        "| lam=2 | 3 [2, 4] | 2 of 4 |\n| adaptive | 1 [0, 2] | 3 of 4 |\n"
        "| adaptive_scaled | 7 [6, 8] | 1 of 4 |\n\n## Studies not yet run\n\n- task B: `c`\n")
    study = make_tables.STUDIES[0]
    cell = make_tables.rules_cell(dataclasses.replace(study, rules="task A"), tmp_path)
    assert cell == ("scaled 1, paper 3 of 4 (λ = 2: 2)"
                    " ([lambda_rules.md](benchmarks/reports/lambda_rules.md))")
    assert make_tables.rules_cell(dataclasses.replace(study, rules="task B"),
                                  tmp_path) == "not run yet"
    assert make_tables.rules_cell(dataclasses.replace(study, rules=""), tmp_path) == "–"
    with pytest.raises(ValueError, match="task C"):
        make_tables.rules_cell(dataclasses.replace(study, rules="task C"), tmp_path)


def test_the_readmes_rejax_claim_holds_in_the_committed_cross_check():
    """README: our TD3 and SAC are not worse than rejax's on the cartpole and Pendulum-v1;
    the committed cross-check must say so for every learner on both envs."""
    import json

    readme = (ROOT / "README.md").read_text()
    assert "nor our TD3 and SAC than rejax's on the cartpole and Pendulum-v1" in readme
    record = json.loads((ROOT / "benchmarks/results/td3_sac_vs_rejax.json").read_text())
    assert set(record["envs"]) == {"cartpole", "pendulum"}
    for env, rows in record["envs"].items():
        assert set(rows) == {"td3", "sac"}, env
        for algo, row in rows.items():
            mean = sum(row["ours"]) / len(row["ours"])
            assert row["passes"] and mean >= row["rejax_ci95"][0], (env, algo)
    assert record["seeds_per_env"]["pendulum"] >= 60  # a two-valued outcome: many seeds
