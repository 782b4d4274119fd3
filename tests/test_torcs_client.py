"""The SCR client, launcher and TorcsEnv against a stub UDP server on 127.0.0.1."""

import contextlib
import math
import os
import signal
import socket
import subprocess
import sys
import time

import jax
import numpy as np
import pytest

from corerl_jax.priors.racecar import make_racecar_prior
from corerl_jax.torcs import (
    ScrClient,
    ServerEvent,
    ServerLauncher,
    ServerStartError,
    TorcsEnv,
    evaluate,
    protocol,
)
from envs_jax import racecar as rc
from tests.scr_stub import StubServer, sensor_message

INIT = "SCR(init -45 -19 -12 -7 -4 -2.5 -1.7 -1 -0.5 0 0.5 1 1.7 2.5 4 7 12 19 45)"


def _zero_hp(agent, **values):
    """One run's traced values on ``agent``'s struct: ``values``, every other field 0."""
    from corerl_jax.learners import hparam_names, hparams

    return hparams(agent.config, **{**dict.fromkeys(hparam_names(type(agent.config)), 0.0),
                                    **values})


@pytest.fixture
def server():
    s = StubServer()
    yield s
    s.close()


def client_for(server, **kw):
    kw.setdefault("timeout_s", 0.2)
    kw.setdefault("retries", 3)
    return ScrClient(host="127.0.0.1", port=server.port, **kw)


# --- protocol --------------------------------------------------------------------------
def test_init_message_and_action_format_are_the_scr_strings():
    assert protocol.init_message() == INIT
    assert protocol.format_action({"accel": 1, "steer": -0.25}) == (
        "(accel 1)(brake 0)(gear 1)(steer -0.25)(clutch 0)(focus 0)(meta 0)")
    a = protocol.torcs_action([2.0, 0.5, -1.0], speed_kmh=95.0, restart=True)
    assert a == {"accel": 0.5, "brake": 0.0, "gear": 3, "steer": 1.0, "clutch": 0.0,
                 "focus": 0, "meta": 1}
    assert [protocol.gear_for_speed(v) for v in (0, 50, 51, 111, 200)] == [1, 1, 2, 4, 6]
    with pytest.raises(ValueError, match="unknown key"):
        protocol.format_action({"throttle": 1})
    with pytest.raises(ValueError, match="19 angles"):
        protocol.init_message([0.0, 1.0])


def test_sensor_parsing_and_the_observation_scalings():
    s = protocol.parse_sensors(sensor_message(speed=60.0, tp=-0.3, angle=0.5, rpm=5000))
    assert s["speedX"] == 60.0 and s["angle"] == 0.5 and len(s["track"]) == 19
    assert s["wheelSpinVel"] == [40.0, 41.0, 42.0, 43.0] and len(s["opponents"]) == 36
    obs = protocol.original_observation(s)
    want_head = [60 / 300, 0.5 / math.pi, -0.3, 0.3 / 300, -0.1 / 300, 0.5]
    np.testing.assert_allclose(obs[:6], want_head, rtol=1e-6)
    np.testing.assert_allclose(obs[rc.OBS_WHEELS], [0.40, 0.41, 0.42, 0.43], rtol=1e-6)
    np.testing.assert_allclose(obs[rc.OBS_TRACK], (7.5 + np.arange(19)) / 200, rtol=1e-6)
    with pytest.raises(ValueError, match="not an SCR"):
        protocol.parse_sensors("hello")
    with pytest.raises(ValueError, match="not numbers"):
        protocol.parse_sensors("(speedX fast)")
    del s["track"]
    with pytest.raises(ValueError, match="'track' missing"):
        protocol.original_observation(s)


def test_reward_and_termination_rules_match_the_jax_env():
    s = protocol.parse_sensors(sensor_message(speed=72.0, tp=0.2, angle=0.1))
    p = rc.Params()
    x = np.asarray(rc.initial_state(p, 0.0, 1.5, -0.1, 72.0))  # angle = -xi
    want = float(rc.progress_reward(p, x))
    assert protocol.progress_reward(s) == pytest.approx(want, rel=1e-5)
    assert protocol.reward_and_termination(s, 0.0, 50) == (pytest.approx(want), False, "")
    off = protocol.parse_sensors(sensor_message(tp=1.5))
    assert protocol.reward_and_termination(off, 0.0, 100)[1] is False  # not judged yet
    assert protocol.reward_and_termination(off, 0.0, 101) == (-200.0, True, "off_track")
    back = protocol.parse_sensors(sensor_message(angle=2.0))
    assert protocol.reward_and_termination(back, 0.0, 3)[1:] == (True, "backwards")
    hit = protocol.parse_sensors(sensor_message(damage=10.0))
    assert protocol.reward_and_termination(hit, 5.0, 3)[0] == -1.0


# --- client ----------------------------------------------------------------------------
def test_identification_and_message_round_trip(server):
    with client_for(server) as c:
        c.identify()
        assert server.inits == [INIT]
        first = c.receive()
        assert isinstance(first, dict) and first["speedX"] == 0.0
        c.send_action({"accel": 1.0, "gear": 1})
        second = c.receive()
        assert second["speedX"] == 2.0
        assert server.actions[0] == {"accel": 1.0, "brake": 0.0, "gear": 1.0, "steer": 0.0,
                                     "clutch": 0.0, "focus": 0.0, "meta": 0.0}


def test_identification_retries_until_the_server_answers():
    s = StubServer(ignore_inits=2)
    try:
        with client_for(s, retries=4) as c:
            c.identify()
        assert len(s.inits) == 3
    finally:
        s.close()


def test_a_silent_server_gives_a_clear_timeout_after_retries(server):
    server.mode = "silent"
    c = client_for(server, timeout_s=0.1, retries=3)
    t0 = time.monotonic()
    with pytest.raises(TimeoutError, match=rf"127.0.0.1:{server.port}.*3 tries of 0.1 s"):
        c.identify()
    assert 0.25 < time.monotonic() - t0 < 2.0
    c.identified = True  # as if the server died after identifying us
    with pytest.raises(TimeoutError, match=r"3 x 0\.1 s"):
        c.receive()
    c.close()


def test_shutdown_is_reported_as_an_event_and_ends_the_episode():
    s = StubServer(shutdown_after=3)
    try:
        env = TorcsEnv(client_for(s), max_steps=50)
        env.reset()
        results = [env.step([0.0, 1.0, 0.0]) for _ in range(4)]
        assert [r[2] for r in results] == [False, False, False, True]
        assert results[-1][4]["event"] == "shutdown"
        env.close()
    finally:
        s.close()


def test_reset_restarts_with_meta_and_identifies_again(server):
    env = TorcsEnv(client_for(server), max_steps=5)  # no relaunch hook: meta 1
    obs, _ = env.reset()
    assert obs.shape == (rc.OBS_SIZE,)
    for _ in range(2):
        env.step([0.0, 1.0, 0.0])
    env.reset()
    assert server.actions[-1]["meta"] == 1.0 and len(server.inits) == 2
    c = env.client
    c.send_action({"meta": 1})
    assert c.receive() is ServerEvent.RESTART and not c.identified
    env.close()


def test_torcs_env_window_time_limit_and_lap_time():
    s = StubServer(lap_ticks=3, grid_ticks=2)
    try:
        env = TorcsEnv(client_for(s), max_steps=12)
        obs0, _ = env.reset()
        np.testing.assert_allclose(obs0[rc.OBS_TP_HIST], 0.1, rtol=1e-6)  # padded
        obs1, r, term, trunc, info = env.step([0.0, 1.0, 0.0])
        assert obs1[rc.OBS_SPEED_X] == pytest.approx(2.0 / 300) and not (term or trunc)
        assert obs1[rc.OBS_RPM_HIST][0] == pytest.approx(obs0[rc.OBS_RPM])
        assert r == pytest.approx(protocol.progress_reward(info["sensors"]))
        assert math.isnan(info["lap_time"]) and info["laps"] == []
        out = evaluate(env, lambda o: np.array([0.0, 1.0, 0.0]), episodes=2)
        assert [o["steps"] for o in out] == [12, 12]
        assert all(o["reason"] == "time_limit" for o in out)
        # laps end at ticks 5, 8, 11: the first from the grid (0.1 s), then 0.06 s laps
        for o in out:
            np.testing.assert_allclose(o["laps"], [0.1, 0.06, 0.06], rtol=1e-4)
            assert o["lap_time"] == pytest.approx(0.1) and o["best_lap"] == pytest.approx(0.06)
        env.close()
    finally:
        s.close()


def test_episodes_are_timed_by_the_server_clock():
    s = StubServer()
    try:  # 0.02 s per stub tick: 0.2 s of race time is 10 steps
        env = TorcsEnv(client_for(s), max_seconds=0.2, max_steps=50)
        assert evaluate(env, lambda o: np.array([0.0, 1.0, 0.0]))[0]["steps"] == 10
        env.close()
    finally:
        s.close()


def test_off_track_after_the_grace_period_ends_with_minus_200():
    s = StubServer(off_track_after=50)
    try:
        env = TorcsEnv(client_for(s), max_steps=500)
        env.reset()
        rewards, done, info = [], False, {}
        while not done:
            _, r, done, _, info = env.step([0.0, 0.2, 0.0])
            rewards.append(r)
        assert len(rewards) == 102 and rewards[-1] == -200.0 and info["reason"] == "off_track"
        env.close()
    finally:
        s.close()


def test_a_dead_server_is_relaunched_by_the_hook(server):
    calls = []

    def relaunch():
        calls.append(1)
        server.revive()

    env = TorcsEnv(client_for(server, timeout_s=0.1, retries=2), relaunch=relaunch)
    env.reset()
    server.mode = "silent"
    *_, terminated, truncated, info = env.step([0.0, 1.0, 0.0])
    assert (terminated, truncated, info["relaunched"], len(calls)) == (False, True, True, 1)
    obs, _ = env.reset()  # identifies with the relaunched server
    assert obs.shape == (rc.OBS_SIZE,) and len(server.inits) == 2
    # without a hook the timeout propagates
    server.mode = "silent"
    bare = TorcsEnv(client_for(server, timeout_s=0.1, retries=2))
    with pytest.raises(TimeoutError):
        bare.reset()
    env.close()
    bare.close()


def test_the_pid_prior_drives_the_stub_through_the_host_env(server):
    prior = make_racecar_prior()
    env = TorcsEnv(client_for(server), max_steps=10)
    out = evaluate(env, lambda o: np.asarray(prior(o)), episodes=1)
    assert out[0]["steps"] == 10
    # the stub reports a constant trackPos 0.1 and rpm 4000: P and I terms only
    first = server.actions[0]
    assert first["accel"] == pytest.approx(3.97 * 0.06 + 0.01 * 5 * 0.06, abs=1e-4)
    assert first["steer"] == pytest.approx(-0.97 * 0.1 - 0.05 * 5 * 0.1, abs=1e-4)
    assert first["brake"] == 0.0 and first["gear"] == 1.0
    env.close()


def test_launcher_stops_only_its_own_child():
    bystander = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(30)"])
    try:
        launcher = ServerLauncher([sys.executable, "-c", "import time; time.sleep(30)"],
                                  startup_wait_s=0.0, stop_timeout_s=2.0, lockstep_us=None)
        launcher.start()
        first = launcher.process.pid
        assert launcher.running
        launcher.restart()
        assert launcher.running and launcher.process.pid != first
        launcher.stop()
        assert not launcher.running
        assert bystander.poll() is None  # untouched
    finally:
        bystander.terminate()
        bystander.wait(timeout=5)
    with pytest.raises(ValueError, match="empty"):
        ServerLauncher("")
    # lock-step by default: TORCS' -t (microseconds), unless the command sets it
    assert ServerLauncher("torcs -r a.xml").args == ["torcs", "-r", "a.xml", "-t", "1000000"]
    assert ServerLauncher("torcs -t 5000 -r a.xml").args[-2:] == ["-r", "a.xml"]
    with pytest.raises(ValueError, match="lockstep_us"):
        ServerLauncher("torcs", lockstep_us=0)


def test_host_loop_trains_ddpg_against_the_stub(server):
    from corerl_jax.learners import ddpg
    from corerl_jax.torcs import train_ddpg

    agent = ddpg.DDPG(rc.RacecarEnv(max_seconds=1.0),
                      ddpg.DDPGConfig.create(hidden=(8, 8), buffer_size=64, batch_size=4),
                      eval_every=0)
    hp = _zero_hp(agent, **{"lam": 4.0,
                              "actor_lr": 1e-4, "critic_lr": 1e-3, "gamma": 0.99, "tau": 1e-3,
                              "noise_sigma": 0.1, "noise_theta": 0.15, "noise_dt": 0.01})
    env = TorcsEnv(client_for(server), max_steps=12)
    ts, hist = train_ddpg(env, agent, hp, make_racecar_prior(), jax.random.PRNGKey(0), 2)
    assert [h["steps"] for h in hist] == [12, 12]
    assert int(ts.env_steps) == 24 and int(ts.buffer.size) == 24
    assert all(h["lam_mean"] == pytest.approx(4.0) for h in hist)
    env.close()


def _train_on_stub(server, episodes, ddpg_options=None, mixing=None, **values):
    """``train_ddpg`` against ``server`` for ``episodes`` of 12 steps: (agent, state, history)."""
    from corerl_jax.learners import ddpg
    from corerl_jax.torcs import train_ddpg

    config = ddpg.DDPGConfig.create(hidden=(8, 8), buffer_size=64, batch_size=4,
                                    mixing=mixing, **(ddpg_options or {}))
    agent = ddpg.DDPG(rc.RacecarEnv(max_seconds=1.0), config, eval_every=0)
    hp = _zero_hp(agent, **{"actor_lr": 1e-4, "critic_lr": 1e-3, "gamma": 0.99, "tau": 1e-3,
                            "noise_sigma": 0.1, "noise_theta": 0.15, "noise_dt": 0.01,
                            **values})
    env = TorcsEnv(client_for(server), max_steps=12)
    try:
        ts, hist = train_ddpg(env, agent, hp, make_racecar_prior(), jax.random.PRNGKey(0),
                              episodes)
    finally:
        env.close()
    return agent, ts, hist


def test_the_host_loop_stores_the_executed_action_and_its_lambda_for_train_on_executed(
        server):
    # the host loop once built its own transitions: no lambda stored, and train_on
    # executed could not learn at all; now it is the learner's own step
    agent, ts, hist = _train_on_stub(server, 1, {"train_on": "executed"}, lam=4.0)
    n = int(ts.buffer.size)
    assert n == 12 and hist[0]["steps"] == 12
    data = jax.tree.map(lambda x: np.asarray(x[:n]), ts.buffer.data)
    np.testing.assert_array_equal(data.lam, np.full(n, 4.0, np.float32))
    mixed = np.clip(data.u_rl / 5.0 + 4.0 / 5.0 * data.u_prior, np.asarray(agent.low),
                    np.asarray(agent.high))
    np.testing.assert_allclose(data.action, mixed, rtol=1e-5, atol=1e-6)
    assert not np.allclose(data.action, data.u_rl)  # the mixed action, not the learner's
    # ... and it is what the server was sent (its steer, accel and brake)
    sent = np.array([[a["steer"], a["accel"], a["brake"]] for a in server.actions[-n:]])
    np.testing.assert_allclose(data.action, sent, rtol=1e-5, atol=1e-6)
    # it learned (the executed critic's target needs the prior): the nets left their targets
    leaves = zip(jax.tree.leaves(ts.critic), jax.tree.leaves(ts.target_critic), strict=True)
    assert any(not np.array_equal(a, b) for a, b in leaves)


def test_the_host_loop_updates_the_per_episode_lambda_of_the_adaptive_variant(server):
    # lam_schedule episode_mean: each episode mixes with the rule's mean over the one
    # before (after the warm-up episode, which mixes with lam_warmup)
    mixing = {"lam_schedule": "episode_mean", "warmup_episodes": 1}
    _, ts, hist = _train_on_stub(server, 3, mixing=mixing, adaptive=1.0, lam_max=15.0,
                                 lam_c=0.3, lam_warmup=10.0, warmup_episodes=1.0)
    lams = [h["lam_mean"] for h in hist]
    assert lams[0] == pytest.approx(10.0)
    assert all(0.0 < lam < 15.0 and lam != pytest.approx(10.0) for lam in lams[1:]), lams
    assert lams[1] != pytest.approx(lams[2])  # a new mean each episode
    assert 0.0 < float(ts.lam.lam_episode) < 15.0 and float(ts.lam.lam_episode) != lams[2]


# --- the real server's behaviours (issue 19) ---------------------------------------------
def test_after_a_stall_the_client_acts_on_the_newest_message():
    # TORCS' default: 10 ms for an answer, then it runs the tick anyway and queues
    # another sensor message; a client reading the oldest stays behind for good
    s = StubServer(timeout_s=0.01)
    try:
        env = TorcsEnv(client_for(s), max_steps=1000)
        env.reset()
        time.sleep(0.4)  # e.g. the first call of a jitted policy
        for _ in range(30):
            *_, info = env.step([0.0, 0.0, 0.0])
        lag = s.tick - info["sensors"]["distRaced"]  # the stub's tick counter
        assert lag <= 5, f"acting {lag} ticks late"
        assert info["stale"] >= 20  # the messages queued during the stall were skipped
        env.close()
    finally:
        s.close()


def test_reset_with_a_relaunch_hook_relaunches_instead_of_meta_1():
    s = StubServer(console=True)  # torcs -r: meta 1 crashes the server
    calls = []

    def relaunch():
        calls.append(1)
        s.revive()

    try:
        env = TorcsEnv(client_for(s, timeout_s=0.2, retries=2), max_steps=3,
                       relaunch=relaunch)
        out = evaluate(env, lambda o: np.array([0.0, 1.0, 0.0]), episodes=3)
        assert [o["steps"] for o in out] == [3, 3, 3]
        assert s.crashes == 0 and not any(a["meta"] == 1 for a in s.actions)
        assert len(calls) == 2 and len(s.inits) == 3  # one relaunch per later episode
        env.close()
    finally:
        s.close()


_UDP_CHILD = """
import os, socket, sys, time
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
s.bind(("127.0.0.1", int(sys.argv[1])))
open(sys.argv[2], "w").write(str(os.getpid()))
time.sleep(60)
"""


def _free_port():
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    probe.bind(("127.0.0.1", 0))
    port = probe.getsockname()[1]
    probe.close()
    return port


def _port_free(port):
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        probe.bind(("127.0.0.1", port))
        return True
    except OSError:
        return False
    finally:
        probe.close()


def _running(pid):
    """Alive and not a zombie (an orphan's zombie lingers where init does not reap)."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except FileNotFoundError:
        return False


def test_launcher_stops_the_server_behind_a_wrapper_without_exec(tmp_path):
    # Debian's `torcs` is a shell script that runs the binary without exec: killing the
    # shell alone leaves the server holding its UDP port
    port = _free_port()
    child, pidfile = tmp_path / "server.py", tmp_path / "server.pid"
    child.write_text(_UDP_CHILD)
    wrapper = tmp_path / "torcs"
    wrapper.write_text(f'#!/bin/sh\n"{sys.executable}" "{child}" {port} "{pidfile}"\n'
                       'echo "server exited"\n')
    wrapper.chmod(0o755)
    launcher = ServerLauncher([str(wrapper)], startup_wait_s=0.0, stop_timeout_s=2.0,
                              lockstep_us=None)
    server_pid = None
    try:
        launcher.start()
        for _ in range(200):
            if pidfile.exists() and pidfile.read_text():
                break
            time.sleep(0.02)
        server_pid = int(pidfile.read_text())
        assert server_pid != launcher.process.pid and not _port_free(port)
        launcher.stop()
        assert _port_free(port), "the server behind the wrapper still holds its port"
        assert not _running(server_pid)
    finally:
        if server_pid is not None:
            with contextlib.suppress(ProcessLookupError):
                os.kill(server_pid, signal.SIGKILL)  # only the one this test started


def test_the_start_hold_passes_in_reset_and_a_car_at_rest_is_not_going_backwards():
    # the server holds the car for about 48 ticks (curLapTime from -0.96 s); a car at
    # rest reads speedX -0.0067 km/h
    s = StubServer(hold_ticks=48, rest_speed=-0.0067)
    try:
        env = TorcsEnv(client_for(s), max_steps=130)
        _, info = env.reset()
        assert info["hold_steps"] == 48
        assert info["sensors"]["curLapTime"] >= 0.0 and len(s.actions) == 48
        assert all(a["accel"] == 0.0 for a in s.actions)  # a neutral action meanwhile
        out = evaluate(env, lambda o: np.zeros(3), episodes=1)  # standing still
        assert out[0]["steps"] == 130 and out[0]["reason"] == "time_limit"
        env.close()
    finally:
        s.close()
    at_rest = protocol.parse_sensors(sensor_message(speed=-0.0067))
    assert protocol.reward_and_termination(at_rest, 0.0, 101)[1:] == (False, "")
    rolling_back = protocol.parse_sensors(sensor_message(speed=-2.0))
    assert protocol.reward_and_termination(rolling_back, 0.0, 101)[1:] == (True, "no_progress")


def test_the_learn_step_donates_the_state():
    # not donating copies the replay buffer on every step (8.7 against 2.9 ms per step
    # with 100k transitions), more than the server's 10 ms with the rest of a step
    from corerl_jax.learners import ddpg
    from corerl_jax.torcs.env import make_act_step, make_learn_step

    agent = ddpg.DDPG(rc.RacecarEnv(max_seconds=1.0),
                      ddpg.DDPGConfig.create(hidden=(8, 8), buffer_size=64, batch_size=4),
                      eval_every=0)
    hp = _zero_hp(agent, **{"lam": 1.0,
                              "actor_lr": 1e-4, "critic_lr": 1e-3, "gamma": 0.99, "tau": 1e-3})
    prior = make_racecar_prior()
    ts = jax.tree.map(lambda x: jax.numpy.array(x, copy=True),
                      agent.init(jax.random.PRNGKey(0), hp))
    z = np.zeros(rc.OBS_SIZE, np.float32)
    zero = np.float32(0.0)
    _, step = make_act_step(agent, hp, prior)(ts, z, z, zero, agent.episode_noise(ts), 0, 0)
    old = ts.buffer.data.obs
    ts, _ = make_learn_step(agent, hp, prior)(ts, z, step, np.float32(1.0), z, zero, zero)
    assert old.is_deleted() and int(ts.buffer.size) == 1


def test_evaluate_calls_the_policy_once_before_the_race():
    # a policy's first call can take seconds (JAX compiling); against the 10 ms server
    # that first call would leave the car on its last action for that long
    s = StubServer(timeout_s=0.01)
    calls = []

    def slow_first(obs):
        calls.append(1)
        if len(calls) == 1:
            time.sleep(0.3)
        return np.array([0.0, 0.5, 0.0])

    try:
        env = TorcsEnv(client_for(s), max_steps=20)
        out = evaluate(env, slow_first)
        assert out[0]["steps"] == 20 and out[0]["stale"] < 10
        assert len(calls) == 21
        env.close()
    finally:
        s.close()


def test_train_ddpg_compiles_its_steps_before_the_first_episode():
    from corerl_jax.learners import ddpg
    from corerl_jax.torcs import train_ddpg

    s = StubServer(timeout_s=0.01)
    try:
        agent = ddpg.DDPG(rc.RacecarEnv(max_seconds=1.0),
                          ddpg.DDPGConfig.create(hidden=(8, 8), buffer_size=64, batch_size=4),
                          eval_every=0)
        hp = _zero_hp(agent, **{"lam": 4.0,
                                  "actor_lr": 1e-4, "critic_lr": 1e-3, "gamma": 0.99,
                                  "tau": 1e-3, "noise_sigma": 0.1, "noise_theta": 0.15,
                                  "noise_dt": 0.01})
        env = TorcsEnv(client_for(s), max_steps=30)
        _, hist = train_ddpg(env, agent, hp, make_racecar_prior(), jax.random.PRNGKey(0), 1)
        # compiling inside the episode costs seconds: hundreds of 10 ms ticks
        assert hist[0]["steps"] == 30 and hist[0]["stale"] < 30, hist[0]
        env.close()
    finally:
        s.close()


def test_a_script_that_dies_does_not_leave_its_server_running(tmp_path):
    port = _free_port()
    child, pidfile = tmp_path / "server.py", tmp_path / "server.pid"
    child.write_text(_UDP_CHILD)
    script = tmp_path / "crash.py"
    script.write_text(
        "import sys, time\n"
        "from corerl_jax.torcs import ServerLauncher\n"
        f"la = ServerLauncher([sys.executable, {str(child)!r}, '{port}', {str(pidfile)!r}],"
        " startup_wait_s=0.0, lockstep_us=None)\n"
        "la.start()\n"
        f"while not open({str(pidfile)!r}, 'a+').tell():\n"
        "    time.sleep(0.02)\n"
        "raise RuntimeError('the training script failed')\n")
    err = tmp_path / "stderr.txt"
    with open(err, "w") as f:  # a file, not a pipe: a surviving server would hold a pipe
        subprocess.run([sys.executable, str(script)], stdout=subprocess.DEVNULL, stderr=f,
                       timeout=60)
    assert "the training script failed" in err.read_text()
    server_pid = int(pidfile.read_text())
    try:
        assert not _running(server_pid) and _port_free(port)
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.kill(server_pid, signal.SIGKILL)  # only the one this test started


def test_a_server_that_dies_at_start_is_one_line_with_its_stderr():
    # a bind failure (port taken by another server) exits at once: said at start, not as a
    # later "did not identify" timeout
    code = "import sys; print('Error: cannot bind socket', file=sys.stderr); sys.exit(3)"
    launcher = ServerLauncher([sys.executable, "-c", code], startup_wait_s=5.0,
                              lockstep_us=None)
    t = time.monotonic()
    with pytest.raises(ServerStartError) as info:
        launcher.start()
    assert time.monotonic() - t < 4.0  # it does not sit out the whole wait
    msg = str(info.value)
    assert "\n" not in msg and "exited with code 3 during its 5 s start-up wait" in msg
    assert "its stderr ends: 'Error: cannot bind socket'" in msg
    assert not launcher.running


def test_a_server_that_runs_but_never_identifies_says_so_with_its_stderr():
    port = _free_port()
    code = ("import socket, sys, time; s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM);"
            f" s.bind(('127.0.0.1', {port})); print('no race configured', file=sys.stderr,"
            " flush=True); time.sleep(30)")
    launcher = ServerLauncher([sys.executable, "-c", code], startup_wait_s=0.5,
                              stop_timeout_s=2.0, lockstep_us=None)
    try:
        launcher.start()
        env = TorcsEnv(ScrClient(host="127.0.0.1", port=port, timeout_s=0.1, retries=2),
                       relaunch=launcher, relaunch_tries=0)
        with pytest.raises(TimeoutError) as info:
            env.reset()
        msg = str(info.value)
        assert "did not identify" in msg and "is running" in msg
        assert "its stderr ends: 'no race configured'" in msg and "\n" not in msg
        env.close()
    finally:
        launcher.stop()


def test_serial_lock_holds_other_workers_out():
    from tests.serial import serial

    name = f"test-{os.getpid()}"
    code = ("import sys; sys.path.insert(0, sys.argv[1]); from tests.serial import serial;"
            f" cm = serial({name!r}, timeout_s=0.3)\ntry:\n cm.__enter__()\nexcept"
            " TimeoutError:\n sys.exit(7)")
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    with serial(name):  # another process (a worker) waits, then gives up
        busy = subprocess.run([sys.executable, "-c", code, root], timeout=30, check=False)
    free = subprocess.run([sys.executable, "-c", code, root], timeout=30, check=False)
    assert busy.returncode == 7 and free.returncode == 0
