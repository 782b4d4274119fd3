"""Fig. 4 redrawn (corerl_jax.stability.figures): replay-buffer states, data check, the PNG."""

from __future__ import annotations

import numpy as np

from corerl_jax import stability as st
from corerl_jax.runtime import checkpoint
from corerl_jax.stability.robust import RobustCertificate, RobustResult

CAP, STEPS = 12, 2  # buffer slots per run, steps per episode


def _fake_sweep(tmp_path, lams=(0.0, 4.0, float("nan")), seeds=2):
    """A checkpoint whose state has a replay buffer like DDPG's: run g's slot i holds the
    state [g, i, 0, 0]; buffers have wrapped (ptr = 5, size = CAP)."""
    G = len(lams) * seeds
    obs = np.zeros((G, CAP, 4), np.float32)
    obs[:, :, 0] = np.arange(G)[:, None]
    obs[:, :, 1] = np.arange(CAP)[None, :]
    nxt = obs.copy()
    nxt[:, :, 2] = 1.0
    u = np.full((G, CAP, 1), 3.0, np.float32)
    state = {"buffer": {"data": {"obs": obs, "next_obs": nxt, "u_rl": u},
                        "ptr": np.full(G, 5, np.int32), "size": np.full(G, CAP, np.int32)}}
    checkpoint.save(tmp_path, 1, state, {"x": np.zeros((G, 1), np.float32)}, {"a": 1}, 1)
    np.savez(tmp_path / "probes.npz", lam=np.asarray(lams))
    return tmp_path


def test_replay_rows_takes_the_newest_slots_per_fixed_lambda_run(tmp_path):
    d = _fake_sweep(tmp_path)
    rows = st.replay_rows(d, last_episodes=3, fields=("obs", "u_rl"), episode_steps=STEPS)
    assert sorted(rows) == [0.0, 4.0]  # the adaptive (NaN) variant is left out
    obs = rows[4.0]["obs"]
    assert obs.shape == (2 * 3 * STEPS, 4) and rows[4.0]["u_rl"].shape == (12, 1)
    # runs 2 and 3 (variant-major), slots 4, 3, 2, 1, 0, 11 (newest first, wrapped)
    np.testing.assert_array_equal(obs[:6, 0], 2)
    np.testing.assert_array_equal(obs[:6, 1], [4, 3, 2, 1, 0, 11])
    np.testing.assert_array_equal(obs[6:, 0], 3)
    vis = st.visited_states(d, last_episodes=3, episode_steps=STEPS)
    np.testing.assert_array_equal(vis[0.0], rows[0.0]["obs"])
    assert st.visited_states(tmp_path / "nothing") == {}


def _cert(lam, scale):
    P = np.diag([1.0, 1.0, 1.0 / scale**2, 1.0])
    return RobustCertificate(lam=lam, certified=True, reason="", P=P, level=1.0,
                             bounds=np.sqrt(np.diag(np.linalg.inv(P))), region=(0.1, 1.0),
                             rate=0.2, G=np.zeros(4), check={})


def test_certificate_on_data_counts_leavers():
    c = _cert(16.0, 0.5)
    s = np.array([[0.0, 0, 0.1, 0], [0.0, 0, 0.1, 0], [0.0, 0, 0.9, 0]])
    s1 = np.array([[0.0, 0, 0.2, 0], [0.0, 0, 0.6, 0], [0.0, 0, 0.1, 0]])
    out = st.certificate_on_data(c, {"obs": s, "next_obs": s1, "u_rl": [[1.0], [12.0], [0.0]]},
                                 10.0)
    assert out == {"n": 3, "inside": 2, "left": 1, "left_with_u_rl_out_of_bounds": 1,
                   "inside_u_rl_out_of_bounds": 1}


def test_plot_certified_sets_writes_a_png(tmp_path):
    certs = (RobustCertificate(lam=0.0, certified=False, reason="unstable"),
             _cert(8.0, 0.2), _cert(16.0, 0.1))
    res = RobustResult(lams=np.array([0.0, 8.0, 16.0]), certificates=certs, K=np.ones(4),
                       u_max=10.0, tau=0.02, model_error=0.6, plants="segment", seconds=1.0)
    rng = np.random.default_rng(0)
    visited = {lam: rng.normal(size=(500, 4)) * 0.1 for lam in (0.0, 8.0, 16.0)}
    adv = [None, {"theta_max": 0.2, "theta_reachable": 0.05},
           {"theta_max": 0.1, "theta_reachable": 0.02}]
    out = st.plot_certified_sets(res, tmp_path / "f" / "stability.png", visited, adversary=adv)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 20_000
    js = res.to_json()
    assert js["certified"] == [False, True, True] and js["theta_bound"][0] is None
    assert js["theta_bound"][2] == 0.1 and js["sets"][1]["level"] == 1.0
