"""Against a real TORCS with the SCR server: the docs' example (PID prior, 2 laps) and a
3-episode DDPG run. Skipped unless ``CORERL_TORCS_COMMAND`` names the server command,
e.g. ``CORERL_TORCS_COMMAND="torcs -r /path/practice_cg1.xml -nofuel -nodamage"`` (a
practice race on CG Speedway 1 with one ``scr_server`` driver, see docs/torcs.md).
``CORERL_TORCS_EPISODE_S`` sets the training episodes' race time (default 30 s).
Nothing here starts a server unless asked to; the launcher stops only what it started.

Each test starts its own server on the race's fixed UDP port (3001), so the tests hold one
lock (:func:`tests.serial.serial`) and run one at a time, also under the suite's default
``-n auto --dist worksteal`` (two servers on one port: the second dies with "cannot bind
socket"). They are also one ``xdist_group`` for ``--dist loadgroup``.
"""

import json
import math
import os

import jax
import numpy as np
import pytest

from corerl_jax.priors.racecar import make_racecar_prior
from corerl_jax.torcs import ScrClient, ServerLauncher, TorcsEnv, evaluate, train_ddpg
from envs_jax import racecar as rc
from tests.serial import serial

COMMAND = os.environ.get("CORERL_TORCS_COMMAND", "")
pytestmark = [pytest.mark.skipif(not COMMAND, reason="set CORERL_TORCS_COMMAND to a real"
                                 " SCR TORCS command to run these"),
              pytest.mark.xdist_group("torcs_real")]


def _zero_hp(agent, **values):
    """One run's traced values on ``agent``'s struct: ``values``, every other field 0."""
    from corerl_jax.learners import hparam_names, hparams

    return hparams(agent.config, **{**dict.fromkeys(hparam_names(type(agent.config)), 0.0),
                                    **values})


@pytest.fixture
def torcs_env():
    with serial("torcs-real-server"):  # one server on port 3001 at a time
        launcher = ServerLauncher(COMMAND, startup_wait_s=3.0)  # lock-step: adds -t 1000000
        launcher.start()  # ServerStartError (one line, its stderr) if it dies at once
        env = TorcsEnv(ScrClient(timeout_s=2.0, retries=10), max_seconds=200.0,
                       relaunch=launcher)
        yield env
        env.close()
        launcher.stop()


def test_the_pid_prior_drives_two_clean_laps(torcs_env):
    prior = make_racecar_prior("pid")
    obs, info = torcs_env.reset()
    assert info["hold_steps"] > 0  # the start hold passed inside reset
    while True:
        obs, _, terminated, truncated, info = torcs_env.step(np.asarray(prior(obs)))
        assert not terminated, f"ended by the rule {info.get('reason')!r}"
        if len(info["laps"]) >= 2 or truncated:
            break
    print(json.dumps({k: info[k] for k in ("laps", "best_lap", "stale", "race_time")}))
    assert len(info["laps"]) == 2 and info["stale"] == 0  # lock-step: no tick missed
    assert 80.0 < info["best_lap"] < 100.0  # the prior's flying lap on CG Speedway 1: ~90 s


def test_three_ddpg_episodes_against_the_server(torcs_env):
    from corerl_jax.learners import ddpg

    torcs_env.max_seconds = float(os.environ.get("CORERL_TORCS_EPISODE_S", "30"))
    agent = ddpg.DDPG(rc.RacecarEnv(), ddpg.DDPGConfig.create(
        hidden=(300, 600), buffer_size=100_000, batch_size=32), eval_every=0)
    hp = _zero_hp(agent, **{"lam": 11.0,
                              "lam_max": 40.0, "lam_c": 0.8, "lam_warmup": 10.0,
                              "actor_lr": 1e-4, "critic_lr": 1e-3, "gamma": 0.99, "tau": 1e-3,
                              "noise_sigma": 0.3, "noise_theta": 0.6, "noise_dt": 1.0})
    ts, hist = train_ddpg(torcs_env, agent, hp, make_racecar_prior("pid"),
                          jax.random.PRNGKey(0), 3)
    print(json.dumps(hist))
    assert len(hist) == 3 and int(ts.env_steps) == sum(h["steps"] for h in hist)
    assert all(h["steps"] > 100 and math.isfinite(h["return"]) for h in hist)
    out = evaluate(torcs_env, lambda o: np.asarray(make_racecar_prior("pid")(o)))
    assert out[0]["steps"] > 100  # the server still answers after training


def test_race_drives_an_exported_policy_on_the_server(tmp_path):
    import corerl_jax
    from corerl_jax.torcs import race, race_table

    res = corerl_jax.run("tests/configs/tiny_racecar.yaml", out=tmp_path / "sweep",
                         figures=False, progress=False, print_fn=lambda *a: None)
    with serial("torcs-real-server"):  # one server on port 3001 at a time
        rc = race.main([str(res.out_dir), "--variant", "lam=5", "--seed", "0", "--laps", "1",
                        "--max-seconds", "20"])
    assert rc == 0
    (row,) = race_table.read_csv(res.out_dir / race_table.RACE_FILE)
    print(json.dumps(row))
    assert row["variant"] == "lam=5" and int(row["steps"]) > 100 and row["stale"] == "0"
    assert row["end"] in ("finished", "time_limit", "backwards")
    # the server's clock ran the whole budget unless the run ended first
    assert row["end"] != "time_limit" or float(row["race_time_s"]) >= 20.0
