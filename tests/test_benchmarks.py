"""The benchmarks' own pieces (fast). Every script's smoke run, ``benchmarks/speed/run.py
--smoke`` and ``benchmarks/speed/gpu_check.py --dry-run`` among them, is in
tests/test_benchmark_scripts.py (marked ``bench``).
"""

import ast
import dataclasses
import importlib.util
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the benchmarks package, as its scripts find it

import envs_jax  # noqa: E402
from benchmarks.speed import benchlib, flops, memory  # noqa: E402


def test_numpy_cartpole_is_our_cartpole():
    env = envs_jax.make("cartpole")
    npc = benchlib.NumpyCartPole(seed=3)
    x = npc.reset()
    es = env.reset_to(jnp.asarray(x))
    for t in range(100):
        u = 12.0 * np.sin(0.3 * t)  # beyond the +-10 N bound at times: both clip
        x, r, trunc = npc.step(u)
        es = env.step(es, jnp.array([u], jnp.float32))
        np.testing.assert_allclose(x, np.asarray(es.pipeline_state), rtol=1e-4, atol=1e-5)
        np.testing.assert_allclose(r, float(es.reward), rtol=1e-4, atol=1e-4)
        assert trunc == bool(es.done)


def test_update_flops_counted_by_hand():
    # 2-2 networks, batch 1: actor 4->2->2->1, critic 4->2, 3->2, 2->1
    f = flops.update_flops((2, 2), batch=1)
    fa = 2 * (4 * 2 + 2 * 2 + 2 * 1)  # 28
    fc = 2 * (4 * 2 + 3 * 2 + 2 * 1)  # 32
    fc_in = 2 * (3 * 2 + 2 * 1)  # 16: input gradients of the critic's 2nd and 3rd layers
    fa_in = 2 * (2 * 2 + 2 * 1)  # 12
    assert f["parts"] == {"target_forward": fa + fc,
                          "critic_forward_backward": fc + fc + fc_in,
                          "actor_forward_backward": fa + fc + fc_in + fa + fa_in}
    assert f["matmul_flops"] == 60 + 80 + 116
    assert f["params"] == (8 + 2 + 4 + 2 + 2 + 1) + (8 + 2 + 6 + 2 + 2 + 1)


def test_memory_per_run_adds_up():
    r = memory.per_run("configs/cartpole_ddpg_cpu.yaml")
    # 100k transitions of obs 4, u_rl 1, u_prior 1, action 1, reward 1, next_obs 4, term 1,
    # lam 1 (the lambda each action was mixed with)
    assert r["buffer_bytes"] == 100_000 * 14 * 4 + 2 * 4  # + int32 ptr and size
    assert r["total_bytes"] >= r["buffer_bytes"] + r["param_bytes"] + r["optimizer_bytes"]
    assert r["largest_grid_24GiB"] == 24 * 2**30 // r["estimate_bytes_per_run"]
    assert jax.devices()  # shapes only: nothing had to compile


def test_ab_chunk_loads_a_revision_under_its_own_package_names(tmp_path):
    """``benchmarks/speed/ab_chunk.py`` runs a git revision beside this checkout in one process:
    the revision's packages are renamed, and so is every import between them, so that
    neither version's code reaches into the other's."""
    if subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True,
                      check=False).returncode:
        pytest.skip("not a git checkout")
    from benchmarks.speed import ab_chunk

    ab_chunk.export_revision("HEAD", tmp_path)
    sweep_src = (tmp_path / "corerl_jax_base" / "sweep" / "runner.py").read_text()
    assert "from corerl_jax_base" in sweep_src
    assert not re.search(r"\b(corerl_jax|envs_jax)\b", sweep_src)
    # imported in a process of its own: importing envs_jax_base registers its envs with
    # brax under the same names as ours, which would outlive the test
    probe = ("import sys; sys.path.insert(0, sys.argv[1]);"
             " import corerl_jax_base.learners.rollout as r;"
             " print(r.__file__, r.PureEnv.__module__)")
    res = subprocess.run([sys.executable, "-c", probe, str(tmp_path)], capture_output=True,
                         text=True, timeout=300, check=False)
    assert res.returncode == 0, res.stderr[-2000:]
    file, env_module = res.stdout.split()[-2:]
    assert Path(file).is_relative_to(tmp_path) and env_module == "envs_jax_base.base"
    with pytest.raises(SystemExit, match="--against no-such-revision"):
        ab_chunk.export_revision("no-such-revision", tmp_path / "none")


def test_ab_chunk_counts_kernels_and_instructions_of_a_compiled_program():
    from benchmarks.speed import ab_chunk

    text = """HloModule m
%fused_computation (param_0: f32[3]) -> f32[3] {
  %param_0 = f32[3]{0} parameter(0)
  %constant.1 = f32[] constant(1)
  %b = f32[3]{0} broadcast(%constant.1), metadata={op_name="jit(run_chunk)/vmap()/A/add"}
  ROOT %add.1 = f32[3]{0} add(%param_0, %b), metadata={op_name="jit(run_chunk)/vmap()/A/add"}
}
ENTRY %main (p: f32[3]) -> f32[3] {
  %p = f32[3]{0} parameter(0)
  %s = f32[3]{0} sine(%p), metadata={op_name="jit(run_chunk)/vmap()/B/jit(_uniform)/sin"}
  ROOT %f = f32[3]{0} fusion(%s), kind=kLoop, calls=%fused_computation
}"""
    # parameters and constants are not counted; fused instructions are
    assert ab_chunk.hlo_size(text) == {"kernels": 1, "instructions": 4}
    assert ab_chunk.instructions_by_scope(text) == [("A/add", 2), ("B/jit(_uniform)", 1),
                                                   ("?", 1)]
    # and a real compiled program parses: a named scope shows as its group

    def f(x):
        with jax.named_scope("SCOPE"):
            return jax.numpy.sin(x) * 2.0 + 1.0

    compiled = jax.jit(f).lower(jax.numpy.ones(8)).compile().as_text()
    size = ab_chunk.hlo_size(compiled)
    assert size["kernels"] >= 1 and size["instructions"] >= 3
    assert any("SCOPE" in name for name, _ in ab_chunk.instructions_by_scope(compiled))


def test_paired_rounds_cancel_a_drifting_machine():
    # the machine slows by 10 % at every call; ours is truly 2x the peer. Timed back to
    # back (the order flipped every other round), the per-round ratios stay within the one
    # call's drift of 2, where a whole round between the two would have compounded it
    calls, speed = [], [1.0]

    def side(name, rate):
        def call():
            calls.append(name)
            speed[0] *= 0.9
            return rate * speed[0]
        return call

    sides = {"ours": side("ours", 2.0), "peer": side("peer", 1.0), "other": side("other", 5.0),
             "solo": side("solo", 3.0)}
    rates, ratios = benchlib.alternate_pairs(
        sides, [("ours", "peer"), ("ours", "other"), ("solo",)], rounds=4, warmup=1)
    assert set(ratios) == {"ours/peer", "ours/other"} and set(rates) == set(sides)
    assert len(ratios["ours/peer"]) == 4 and len(rates["solo"]) == 4
    # the warm-up is round 0; odd rounds reversed (peer first: 2 x 0.9), even ones not
    np.testing.assert_allclose(ratios["ours/peer"], [2 * 0.9, 2 / 0.9] * 2, rtol=1e-12)
    np.testing.assert_allclose(ratios["ours/other"], [0.4 * 0.9, 0.4 / 0.9] * 2, rtol=1e-12)
    assert calls[:5] == ["ours", "peer", "ours", "other", "solo"]  # the warm-up round
    assert calls[5:10] == ["solo", "other", "ours", "peer", "ours"]  # reversed
    with pytest.raises(KeyError, match="nope"):
        benchlib.alternate_pairs(sides, [("ours", "nope")], rounds=1)
    # best of two turns a b a b: the first turn of each (before the slow-downs) counts
    calls.clear()
    speed[0] = 1.0
    _, ratios = benchlib.alternate_pairs(sides, [("ours", "peer")], rounds=1, warmup=0,
                                         best_of=2)
    assert calls == ["ours", "peer", "ours", "peer"]
    np.testing.assert_allclose(ratios["ours/peer"], [2 * 0.9 / 0.81], rtol=1e-12)
    # a pair's own number of turns; the other pairs keep best_of
    calls.clear()
    benchlib.alternate_pairs(sides, [("ours", "peer"), ("ours", "other")], rounds=1, warmup=0,
                             best_of=1, best_of_pair={"ours/peer": 3})
    assert calls == ["ours", "peer"] * 3 + ["ours", "other"]


# A worker for benchlib.Worker: answers each "go" after `sleep` seconds with the core it
# may run on (its affinity, when pinned to one core) or -1.
_WORKER = """
import os, sys, time
print("@@ready", flush=True)
for line in sys.stdin:
    if line.strip() != "go":
        break
    time.sleep(float(sys.argv[1]))
    cpus = os.sched_getaffinity(0) if hasattr(os, "sched_getaffinity") else ()
    print(f"@@{next(iter(cpus)) if len(cpus) == 1 else -1}", flush=True)
"""


def test_a_worker_group_runs_one_pinned_process_per_core_all_at_once():
    cores = benchlib.cores()
    if len(cores) < 2 or not hasattr(os, "sched_setaffinity"):
        pytest.skip("needs two cores and CPU affinity")
    # each pinned worker answers with the one core it may run on
    for cpu in cores[:2]:
        w = benchlib.Worker(["-c", _WORKER, "0"], cpu=cpu)
        try:
            assert w() == cpu
        finally:
            w.close()
    # all asked at once: the group's wall time is one worker's sleep, not their sum
    group = benchlib.WorkerGroup(["-c", _WORKER, "0.5"], work=1.0)
    try:
        assert len(group.workers) == len(cores)
        rate = group()
    finally:
        group.close()
    assert rate > 0.75 * len(cores) / 0.5, rate  # one after the other: 1 / 0.5


def test_a_peer_runs_the_interpreter_it_is_named_and_is_skipped_where_it_lacks_a_package(
        tmp_path, monkeypatch):
    # SBX lives in a venv of its own: --peer-python names its interpreter, which the
    # workers then run, and a package missing THERE skips the peer with how to get it
    from benchmarks.speed import peers

    ran = tmp_path / "ran"
    python = tmp_path / "python"
    python.write_text(f'#!/bin/sh\necho x >> "{ran}"\nexec "{sys.executable}" "$@"\n')
    python.chmod(0o755)
    w = benchlib.Worker(["-c", _WORKER, "0"], python=str(python))
    try:
        assert w() >= -1 and ran.read_text().count("x") == 1
    finally:
        w.close()
    assert benchlib.has_module(str(python), "json")
    assert not benchlib.has_module(str(python), "no_such_module_here")
    assert not benchlib.has_module(str(tmp_path / "no_python"), "json")
    with pytest.raises(benchlib.Skipped, match=rf"no-such is not installed for {python}.*"
                       r"--peer-python or \$CORERL_JAX_PEER_PYTHON"):
        peers._group(["numpy", "10"], 10, (("no_such_module_here", "no-such"),), str(python),
                     peers.SBX_HINT)
    monkeypatch.delenv(benchlib.PEER_PYTHON, raising=False)
    assert benchlib.peer_python() == sys.executable
    import argparse

    p = argparse.ArgumentParser()
    benchlib.add_mode_flags(p)
    benchlib.use_flags(p.parse_args(["--quick", "--peer-python", str(python)]))
    assert benchlib.peer_python() == str(python)


def test_the_same_algorithm_peers_run_our_td3_and_sac_configs():
    # speedup_vs_rejax_td3 / _sac compare the same algorithm: rejax's side must keep the
    # networks, batch, update ratio and TD3's delay and noises of the configs our grid runs
    pytest.importorskip("rejax")
    from benchmarks.speed import peers, same_algorithm, sweep_throughput

    td3 = sweep_throughput.load_config(same_algorithm.CONFIGS["td3"])
    sac = sweep_throughput.load_config(same_algorithm.CONFIGS["sac"])
    assert (td3.algo, sac.algo) == ("td3", "sac")
    half = 10.0  # the cartpole's action half-range: rejax's noises are in action units
    r = peers.rejax_td3_algo(200, td3.td3.policy_delay)
    assert r.policy_delay == td3.td3.policy_delay == 2 and r.batch_size == td3.td3.batch_size
    assert r.actor.hidden_layer_sizes == r.critic.hidden_layer_sizes == td3.td3.hidden
    assert r.exploration_noise == pytest.approx(td3.td3.exploration_noise * half)
    assert r.target_noise == pytest.approx(td3.td3.policy_noise * half)
    assert r.target_noise_clip == pytest.approx(td3.td3.noise_clip * half)
    assert 1 - r.polyak == pytest.approx(td3.td3.tau) and r.gamma == td3.td3.gamma
    s = peers.rejax_sac_algo(200)
    assert s.batch_size == sac.sac.batch_size and s.num_critics == 2 and s.num_epochs == 1
    assert s.actor.hidden_layer_sizes == s.critic.hidden_layer_sizes == sac.sac.hidden
    assert s.target_entropy == sac.sac.target_entropy_per_dim and sac.sac.learn_alpha
    assert 1 - s.polyak == pytest.approx(sac.sac.tau) and s.gamma == sac.sac.gamma
    for algo in (r, s):  # one env, one update per env step, as ours
        assert algo.num_envs == 1 and algo.total_timesteps == algo.eval_freq == 200
    # the DDPG row stays, against TD3 at delay 1 (as close to DDPG as rejax goes)
    assert peers.rejax_td3_algo(200, 1).policy_delay == 1
    assert sweep_throughput.RATIOS["speedup_ddpg_vs_rejax_td3"] == ("ddpg", "grid",
                                                                    "rejax_td3")
    assert same_algorithm.RATIOS["speedup_vs_rejax_td3"] == ("td3_grid", "rejax_td3")
    # our headline sides are the peers' algorithm: the critics take the action at their
    # input (rejax's QNetwork concatenates it), TD3's actor every 2nd env step of the loop
    ours = same_algorithm.our_configs("quick")
    like, updates, sac_like = (ours[k][1] for k in ("td3_grid", "td3_grid_updates", "sac_grid"))
    assert like.td3.critic_action_layer == sac_like.sac.critic_action_layer == 1
    assert (like.td3.delay_clock, updates.td3.delay_clock) == ("steps", "updates")
    assert dataclasses.replace(updates.td3, delay_clock="steps") == like.td3
    assert same_algorithm.RATIOS["speedup_vs_rejax_td3_updates"] == ("td3_grid_updates",
                                                                     "rejax_td3")


def test_ours_is_timed_alone_where_none_of_its_peers_is_set_up():
    # a missing peer (not installed, or smoke mode) must not leave our grid untimed
    from benchmarks.speed import sweep_throughput

    sides = {"ours": lambda: 2.0, "peer": None, "other": lambda: 1.0, "mine": lambda: 3.0}
    infos = {k: {} for k in sides}
    rates, ratios = sweep_throughput.measure_rounds(
        sides, [("ours", "peer"), ("mine", "other"), ("mine", "peer")], infos, "smoke")
    assert set(ratios) == {"mine/other"} and set(rates) == {"ours", "mine", "other"}
    assert infos["ours"]["steps_per_second"] == 2.0 and "steps_per_second" not in infos["peer"]


def test_run_only_measures_the_named_sections_and_keeps_the_others(tmp_path):
    # one section measured again into a whole run's bench.json: the others stay as they
    # were measured, the re-run says its command and load, and a kept sweep section's
    # renamed ratio (DDPG against rejax TD3) is taken again from its stored rounds
    from benchmarks.speed import run

    old = {"command": "python benchmarks/speed/run.py --smoke", "machine": "m", "mode": "smoke",
           "load_average_start": [1.0], "load_average_end": [1.5], "seconds": {"total": 9.0},
           "sections": {"sweep": {"speedup_vs_rejax_td3": 2.0, "table": "sweep table",
                                  "rounds_ratios": {"ddpg": {"grid/rejax_td3": [3.0, 1.0, 2.5]}}},
                        "memory": {"table": "old memory"}}}
    (tmp_path / "bench.json").write_text(json.dumps(old))
    assert run.main(["--smoke", "--only", "memory", "--out", str(tmp_path)]) == 0
    bench = json.loads((tmp_path / "bench.json").read_text())
    assert bench["sections"]["sweep"]["table"] == "sweep table"
    assert bench["sections"]["memory"]["table"] != "old memory"
    assert bench["speedup_ddpg_vs_rejax_td3"] == 2.5
    assert bench["speedup_ddpg_vs_rejax_td3_rounds"] == [3.0, 1.0, 2.5]
    assert "speedup_vs_rejax_td3" not in bench["sections"]["sweep"]  # now the TD3 section's
    assert bench["load_average_end"] == [1.5] and bench["seconds"]["total"] == 9.0
    again = bench["section_runs"]["memory"]
    assert again["command"] == "python benchmarks/speed/run.py --smoke --only memory"
    assert len(again["load_average_start"]) == len(again["load_average_end"]) == 3
    assert "Section `memory` re-measured by" in (tmp_path / "bench.md").read_text()
    with pytest.raises(SystemExit, match="measured in mode 'smoke'"):
        run.main(["--quick", "--only", "memory", "--out", str(tmp_path)])
    with pytest.raises(SystemExit, match=r"no section \['nope'\]"):
        run.main(["--smoke", "--only", "nope", "--out", str(tmp_path)])
    with pytest.raises(SystemExit, match=r"no .*bench\.json"):
        run.main(["--smoke", "--only", "memory", "--out", str(tmp_path / "empty")])


def test_repeatability_judges_ratios_not_rates(tmp_path):
    from benchmarks.speed import repeatability

    def bench(rejax, rate):
        return {"command": "python benchmarks/speed/run.py --quick", "machine": "m",
                "load_average_start": [1.0], "load_average_end": [1.0],
                "seconds": {"total": 60.0}, "speedup_vs_rejax_td3": rejax,
                "speedup_vs_rejax_td3_rounds": [rejax] * 3,
                "speedup_vs_rejax_td3_spread": [rejax, rejax],
                "bare_update_limit_steps_per_s": rate, "env_speedup_vs_numpy": None}

    rows, outside = repeatability.compare([bench(2.0, 1e4), bench(2.2, 2e4)], tol=0.15)
    assert outside == [] and [r[0] for r in rows] == ["`speedup_vs_rejax_td3`",
                                                      "`bare_update_limit_steps_per_s`"]
    assert rows[0][-2:] == ["1.100", "yes"] and rows[1][-2:] == ["2.000", "–"]
    _, outside = repeatability.compare([bench(2.0, 1e4), bench(2.4, 1e4)], tol=0.15)
    assert outside == ["speedup_vs_rejax_td3"]
    for i, b in enumerate([bench(2.0, 1e4), bench(2.4, 1e4)]):
        (tmp_path / str(i)).mkdir()
        (tmp_path / str(i) / "bench.json").write_text(json.dumps(b))
    out = tmp_path / "r.md"
    assert repeatability.main([str(tmp_path / "0"), str(tmp_path / "1"), "--out", str(out)]) == 1
    assert "Outside the tolerance: `speedup_vs_rejax_td3`" in out.read_text()


def test_a_missing_peer_is_skipped_with_the_reason():
    with pytest.raises(benchlib.Skipped, match=r"pip install -e '\.\[bench\]'"):
        benchlib.need("no_such_package_here")


def test_gpu_check_agreement_verdicts_can_fail():
    from benchmarks.speed import gpu_check

    grid = {"variants": ["lam=0"], "episode_return": [[[1.0, 2.0], [3.0, 4.0], [2.0, 2.5]]],
            "prior_return": [[[5.0, 6.0], [7.0, 8.0], [6.0, 6.5]]]}
    starts = {"x0": [[0.1, 0.2]] * 3, "u_prior": [[1.0]] * 3, "prior_return": [5.0, 7.0, 6.0]}
    cpu = {"grid": grid, "starts": starts}
    same = gpu_check.compare(cpu, cpu)
    assert all(same["agree"].values()) and same["returns_agree"]
    assert same["starts_match_the_sweep"]
    off = {"grid": {**grid, "episode_return": [[[101.0, 102.0], [103.0, 104.0], [102.0, 102.5]]]},
           "starts": {**starts, "x0": [[0.1, 0.2 + 1e-3]] * 3}}
    bad = gpu_check.compare(off, cpu)
    assert not bad["agree"]["start_states"] and bad["agree"]["prior_actions"]
    assert not bad["returns_agree"] and bad["returns"][0]["z"] > 3
    assert gpu_check.max_rel([np.nan, 1.0], [np.nan, 1.0]) == 0.0
    assert gpu_check.max_rel([np.nan], [1.0]) == float("inf")


def test_loop_kernels_counts_each_loop_body_and_its_trips():
    from benchmarks.speed import loop_kernels

    def f(x, w):
        def body(c, _):
            return jnp.tanh(c @ w) + 1.0, None
        return jax.lax.scan(body, x, None, length=7)[0]

    x, w = jnp.ones((3, 4)), jnp.ones((4, 4))
    text = jax.jit(f).lower(x, w).compile().as_text()
    ls = loop_kernels.loops(text)
    assert [loop["trips"] for loop in ls] == [7]
    # the product is a kernel, and so is the fused tanh and add
    assert ls[0]["kernels"] >= 2
    assert loop_kernels.kernels(text) >= ls[0]["kernels"]
    names = loop_kernels.kernels_by_name(text, ls[0]["body"], 5)
    assert sum(n for _, n in names) == ls[0]["kernels"]


def test_the_readme_table_shows_every_headline_ratio_the_suite_writes():
    # docs/make_tables.py keeps its own wording of the keys benchlib.HEADLINE_KEYS writes to
    # bench.json; a key missing there would silently drop its row from the README
    spec = importlib.util.spec_from_file_location("make_tables", ROOT / "docs" / "make_tables.py")
    make_tables = importlib.util.module_from_spec(spec)
    sys.modules.setdefault("make_tables", make_tables)
    spec.loader.exec_module(make_tables)
    written = {key: section for key, section, _ in benchlib.HEADLINE_KEYS
               if not key.endswith("_per_s")}  # absolute rates are not the table's
    shown = {key: section for key, section, *_ in make_tables.HEADLINE}
    assert shown == written


def benchmark_imports(root: Path = ROOT) -> dict[str, set[str]]:
    """Each module of ``benchmarks/`` -> the ``benchmarks`` modules it imports, wherever in
    the file (a deferred import hides a circle from Python, not from a reader)."""
    mods = {".".join(p.relative_to(root).with_suffix("").parts).removesuffix(".__init__"): p
            for p in sorted((root / "benchmarks").rglob("*.py"))}
    graph = {}
    for mod, path in mods.items():
        deps = set()
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.Import):
                deps.update(a.name for a in node.names)
            elif isinstance(node, ast.ImportFrom) and node.module:
                # ``from benchmarks.speed import peers`` names a module, ``from m import f`` not
                deps.update(f"{node.module}.{a.name}" if f"{node.module}.{a.name}" in mods
                            else node.module for a in node.names)
        graph[mod] = {d for d in deps if d in mods and d != mod}
    return graph


def test_benchmarks_import_no_circle_and_common_sits_below_both_folders():
    from test_layout import circles

    graph = benchmark_imports()
    assert {"benchmarks.common", "benchmarks.speed.run", "benchmarks.studies.brax_tasks"} <= set(
        graph)
    assert circles(graph) == []
    # the shared helpers import neither folder; a study never imports a speed script, nor
    # the other way round: what both need lives in common.py
    assert graph["benchmarks.common"] == set()
    crossing = {m: sorted(d for d in deps if d.split(".")[1] not in (m.split(".")[1], "common"))
                for m, deps in graph.items() if m.count(".") == 2}
    assert {m: d for m, d in crossing.items() if d} == {}


def test_the_benchmark_import_check_sees_a_deferred_circle(tmp_path):
    (tmp_path / "benchmarks" / "speed").mkdir(parents=True)
    (tmp_path / "benchmarks" / "common.py").write_text("")
    (tmp_path / "benchmarks" / "speed" / "a.py").write_text("from benchmarks.speed import b\n")
    (tmp_path / "benchmarks" / "speed" / "b.py").write_text(
        "def f():\n    import benchmarks.speed.a\n")
    graph = benchmark_imports(tmp_path)
    assert graph["benchmarks.speed.a"] == {"benchmarks.speed.b"}
    assert graph["benchmarks.speed.b"] == {"benchmarks.speed.a"}


def _lambda_rules_entry(title: str, command: str, final: float) -> dict:
    row = {"variant": "adaptive_scaled", "mode": "adaptive", "final": final, "low": final - 1,
           "high": final + 1, "rank": 1, "sat": 0.0, "cert": None, "safe": None,
           "kept": None, "kept_steps": None, "entered": None}
    return {"title": title, "command": command, "config": "c.yaml", "prior_options": [],
            "seed": 2027, "rules": ["scaled"], "lams": [0.0],
            "sizes": {"seeds": 2, "episodes": 5, "config_seeds": 6, "config_episodes": 5},
            "meta": {"setup_seconds": 1.0, "compile_seconds": 2.0, "run_seconds": 3.0},
            "run": None, "rows": [row]}


def test_the_lambda_rules_report_keeps_every_stored_study(tmp_path):
    """--render rebuilds one section per stored study (the list's order, others after),
    says where a study was cut, and lists only the studies not stored as not yet run."""
    from benchmarks.studies import lambda_rules as lr

    first, listed = lr.STUDIES[0], lr.STUDIES[-1]
    store = {"studies": {
        "mine": _lambda_rules_entry("my own study", "python my.py", 7.0),
        listed.key: _lambda_rules_entry(listed.title, listed.command(), 3.0),
        first.key: _lambda_rules_entry(first.title, first.command(), 5.0)}}
    (tmp_path / lr.STORE).write_text(json.dumps(store))
    assert lr.main(["--render", "--report", str(tmp_path)]) == 0
    text = (tmp_path / "lambda_rules.md").read_text()
    heads = [line for line in text.splitlines() if line.startswith("## ")]
    assert heads == ["## Across the studies", f"## {first.title}", f"## {listed.title}",
                     "## my own study", "## Studies not yet run"]
    across = text.split("## Across the studies", 1)[1].split("\n## ", 1)[0]
    f = lr.results.format_number
    assert f"| my own study | – | 1 of 1: {f(7.0)} [{f(6.0)}, {f(8.0)}] | – | – |" in across
    assert "**Reduced**: seeds 2 of the config's 6." in text
    not_run = text.split("## Studies not yet run", 1)[1]
    assert f"`{first.command()}`" not in not_run and f"`{listed.command()}`" not in not_run
    assert f"`{lr.STUDIES[1].command()}`" in not_run
    assert f"| adaptive_scaled | {f(5.0)} [{f(4.0)}, {f(6.0)}] | 1 of 1 |" in text


def test_the_lambda_rules_kept_share_pools_steps_not_episodes():
    """From each episode's first step inside: steps inside over steps from the first inside,
    summed over the episodes that entered (one that never did counts in neither)."""
    from benchmarks.studies import lambda_rules as lr

    # 100-step episodes: 50 inside of 50 from the first; 10 of 40; never inside
    c = {"cert_set_frac": np.array([0.5, 0.1, 0.0]),
         "cert_kept_frac": np.array([1.0, 0.25, np.nan])}
    got = lr.kept_pooled(c, np.ones(3, bool))
    assert got["kept_steps"] == pytest.approx(60 / 90)
    assert got["entered"] == pytest.approx(2 / 3)
    assert lr.kept_pooled({}, np.ones(3, bool)) == {"kept_steps": None, "entered": None}
