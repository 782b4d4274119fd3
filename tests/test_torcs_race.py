"""``python -m corerl_jax.torcs.race``: its refusals, its table, and a race of a tiny
racecar sweep's exported policies on the fake SCR server (tests/scr_stub.py)."""

from __future__ import annotations

import math
import socket
import subprocess
import sys

import pytest

import corerl_jax
from corerl_jax.torcs import race, race_table


def _run(code: str, env_command: str | None = None):
    import os

    env = {k: v for k, v in os.environ.items() if k != race.ENV_COMMAND}
    if env_command is not None:
        env[race.ENV_COMMAND] = env_command
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          env=env, timeout=300)


@pytest.fixture(scope="module")
def sweep(tmp_path_factory):
    out = tmp_path_factory.mktemp("race") / "out"
    return corerl_jax.run("tests/configs/tiny_racecar.yaml", out=out, figures=False,
                          progress=False, print_fn=lambda *a: None)


def _free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_without_a_server_it_refuses_in_one_line_before_jax_is_imported(tmp_path):
    code = ("import sys; from corerl_jax.torcs import race;"
            f" rc = race.main([{str(tmp_path)!r}, '--all']); print(rc, 'jax' in sys.modules)")
    res = _run(code)
    assert res.stdout.split() == ["2", "False"]
    assert res.stderr.count("\n") == 1 and race.ENV_COMMAND in res.stderr


def test_a_bad_variant_or_seed_is_one_line_naming_what_exists(sweep):
    for args, words in (([ "--variant", "lam=3", "--seed", "0"], "lam=0, lam=5, adaptive"),
                        (["--variant", "lam=5", "--seed", "9"], "its seeds: 0..1"),
                        (["--variant", "lam=5"], "--variant needs --seed")):
        code = ("import sys; from corerl_jax.torcs import race;"
                f" rc = race.main([{str(sweep.out_dir)!r}, *{args!r}]);"
                " print(rc, 'jax' in sys.modules)")
        res = _run(code, env_command="never-started")
        assert res.stdout.split() == ["2", "False"], res.stderr
        assert res.stderr.count("\n") == 1 and words in res.stderr, res.stderr


def test_race_all_drives_every_exported_policy_on_the_fake_server(sweep, monkeypatch,
                                                                    capsys):
    port = _free_udp_port()
    monkeypatch.setenv(race.ENV_COMMAND, f"{sys.executable} -m tests.scr_stub --port {port}"
                                         " --lap-ticks 40 --grid-ticks 10")
    rc = race.main([str(sweep.out_dir), "--all", "--laps", "2", "--port", str(port),
                    "--startup-wait", "1", "--timeout", "1"])
    out = capsys.readouterr().out
    assert rc == 0
    rows = race_table.read_csv(sweep.out_dir / race_table.RACE_FILE)
    assert [(r["variant"], r["seed"]) for r in rows] == [
        (x["variant"], str(x["seed"])) for x in sweep.policies]
    for r in rows:  # the stub's laps: 50 ticks from the grid, then 40, of 20 ms
        assert r["finished"] == "1" and r["end"] == "finished"
        assert race_table.laps_of(r) == [1.0, 0.8]
        assert float(r["max_abs_track_pos"]) == 0.1 and r["steps"] == "90"
        assert r["off_track_events"] == "0" and r["stale"] == "0"
        if r["variant"] == "lam=5":  # the prior's throttle weighs 5/6: the stub's car moves
            assert float(r["top_speed_kmh"]) > 0
    assert out.count("/6] ") == 6  # one progress line per run
    summary = race_table.read_csv(sweep.out_dir / race_table.SUMMARY_FILE,
                                  race_table.SUMMARY_COLUMNS)
    assert [s["variant"] for s in summary] == ["lam=0", "lam=5", "adaptive"]
    assert "| lam=5 | 2 | 100 % | 0.9 |" in out


def test_a_stop_mid_race_stops_the_server_and_keeps_the_finished_runs(sweep, monkeypatch,
                                                                      capsys):
    port = _free_udp_port()
    monkeypatch.setenv(race.ENV_COMMAND, f"{sys.executable} -m tests.scr_stub --port {port}"
                                         " --lap-ticks 40 --grid-ticks 10")
    drive, calls, launchers = race.drive, [], []

    def stopped_on_the_second_run(env, *args):
        calls.append(1)
        launchers.append(env.relaunch.process)  # the server running now
        if len(calls) == 2:
            raise KeyboardInterrupt(15)  # what the SIGTERM handler raises
        return drive(env, *args)

    monkeypatch.setattr(race, "drive", stopped_on_the_second_run)
    (sweep.out_dir / race_table.RACE_FILE).unlink(missing_ok=True)
    rc = race.main([str(sweep.out_dir), "--all", "--laps", "1", "--port", str(port),
                    "--startup-wait", "1", "--timeout", "1"])
    assert rc == 143
    assert "stopped after 1 of 6 run(s)" in capsys.readouterr().err
    rows = race_table.read_csv(sweep.out_dir / race_table.RACE_FILE)
    assert len(rows) == 1 and rows[0]["end"] == "finished"
    assert launchers[-1] is not None and launchers[-1].poll() is not None  # it was stopped


def _row(variant, laps, off=0, damage=0, tp=0.2, target=2):
    rec = race_table.RaceRecord()
    for _ in range(off):
        rec.update({"trackPos": 1.5, "speedX": 10.0})
        rec.update({"trackPos": tp, "speedX": 10.0})
    for d in range(damage + 1):
        rec.update({"trackPos": tp, "speedX": 90.0, "damage": float(d)})
    run = {"variant": variant, "lam_mode": "fixed", "lam": 5.0, "seed": 0, "point": {}}
    return rec.row(run, target, laps, sum(laps), 100, 0, "x", 1.0)


def test_the_record_counts_entries_off_the_track_and_damage_growth():
    rec = race_table.RaceRecord()
    for tp, dmg in ((0.1, 0), (1.2, 0), (1.3, 0), (0.5, 5), (-1.1, 5), (0.0, 9)):
        rec.update({"trackPos": tp, "speedX": 50 + 10 * tp, "damage": dmg})
    assert (rec.off_events, rec.off_steps, rec.damage_events) == (2, 3, 2)
    assert rec.max_tp == 1.3 and rec.top_speed == 63.0


def test_the_summary_gives_the_finished_share_and_the_mean_lap_per_variant(tmp_path):
    rows = [_row("lam=5", [96.0, 90.0]), _row("lam=5", [100.0], off=2, damage=1),
            _row("lam=0", [], off=1)]
    path = race_table.write_csv(tmp_path / race_table.RACE_FILE, rows)
    back = race_table.read_csv(path)
    s = {x["variant"]: x for x in race_table.summarize(back)}
    assert s["lam=5"]["finished_share"] == 0.5 and s["lam=5"]["runs"] == 2
    assert s["lam=5"]["mean_lap_s"] == pytest.approx(286.0 / 3)
    assert s["lam=5"]["mean_best_lap_s"] == pytest.approx(95.0)
    assert (s["lam=5"]["off_track_events"], s["lam=5"]["runs_off_track"]) == (2, 1)
    assert s["lam=5"]["damage_events"] == 1
    assert s["lam=0"]["finished_share"] == 0.0 and math.isnan(s["lam=0"]["mean_lap_s"])
    table = race_table.summary_table(list(s.values()))
    assert "| lam=0 | 1 | 0 % | - | 0 |" in table
    race_table.write_summary(tmp_path / race_table.SUMMARY_FILE, list(s.values()))
    (tmp_path / "bad.csv").write_text("variant,seed\nlam=5,0\n")
    with pytest.raises(ValueError, match="lacks the column"):
        race_table.read_csv(tmp_path / "bad.csv")
