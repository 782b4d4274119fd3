"""Every script in ``benchmarks/`` runs: a tiny run of each, in a subprocess (marked ``bench``).

:data:`SMOKES` is the one list of those runs, keyed by the script's path (``::name`` tells
two runs of one script apart). Each run writes into the test's folder, never over the
committed ``benchmarks/reports`` or ``benchmarks/results``, exits 0, and leaves files that
parse; its numbers mean nothing. A peer of the ``[bench]`` extra (rejax, gymnax, torch,
stable-baselines3) or MuJoCo Playground that is not installed: the scripts skip that side
and say so (checked); a run that only measures the peer must fail saying "not installed",
and is then skipped with that reason. The default suite's
:func:`test_every_benchmark_script_has_a_smoke_run` fails for a script missing here.

    python -m pytest -q -m bench tests/test_benchmark_scripts.py
"""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import os
import re
import statistics
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
TINY = "tests/configs/tiny.yaml"
MAIN = re.compile(r"^if __name__ == [\"']__main__[\"']:", re.M)


@dataclasses.dataclass(frozen=True)
class Smoke:
    """One tiny run: ``python SCRIPT *args``. In ``args``, ``{out}`` is the test's output
    folder, ``{sweep}`` a finished tiny sweep's folder and ``{benches}`` a folder of two
    ``bench.json`` runs (``a/``, ``b/``)."""

    args: tuple[str, ...]
    outputs: tuple[str, ...] = ()  # under {out}: each must exist and parse
    peers: tuple[str, ...] = ()  # modules the run measures alone (missing: skipped)
    check: Callable[[Path, str], None] | None = None  # (out, stdout): more checks
    stdin: str | None = None
    env: tuple[tuple[str, str], ...] = ()


def _missing(*modules: str) -> list[str]:
    return [m for m in modules if importlib.util.find_spec(m) is None]


def _all_of(*checks: Callable[[Path, str], None]) -> Callable[[Path, str], None]:
    """Each of ``checks`` on the same run."""
    def check(out: Path, stdout: str) -> None:
        for c in checks:
            c(out, stdout)
    return check


def _says_skipped(peer: str, *files: str) -> Callable[[Path, str], None]:
    """Without ``peer`` installed, the output (stdout and ``files``) says it was skipped."""
    def check(out: Path, stdout: str) -> None:
        if _missing(peer):
            text = stdout + "".join((out / f).read_text() for f in files)
            assert re.search(rf"{peer}\b[^\n]*(skipped|not installed)", text), text[-2000:]
    return check


def _check_run(out: Path, stdout: str) -> None:
    bench = json.loads((out / "bench.json").read_text())
    for key in ("speedup_vs_sequential", "speedup_vs_python_loop", "speedup_vs_sb3",
                "speedup_vs_rejax_td3", "speedup_vs_rejax_sac", "speedup_vs_sbx_td3",
                "speedup_ddpg_vs_rejax_td3", "speedup_vs_rejax_ppo",
                "env_speedup_vs_gymnax_b1024", "env_speedup_vs_numpy", "flop_utilization"):
        assert key in bench
    assert bench["speedup_vs_python_loop"] > 0 and bench["flop_utilization"] > 0
    # gymnax is a peer of the [bench] extra: without it its ratio is absent, with the reason
    has_gymnax = not _missing("gymnax")
    if not has_gymnax:
        assert bench["env_speedup_vs_gymnax_b1024"] is None
        assert "gymnax skipped" in bench["sections"]["env"]["table"]
    # the schema the README's table is made from: median, per-round values, [min, max]
    keys = ("speedup_vs_sequential", "speedup_vs_python_loop", "fraction_of_limit",
            "env_speedup_vs_numpy", "flop_utilization")
    for key in keys + (("env_speedup_vs_gymnax_b1024",) if has_gymnax else ()):
        rounds, spread = bench[f"{key}_rounds"], bench[f"{key}_spread"]
        assert len(rounds) >= 3 and spread == [min(rounds), max(rounds)]
        assert bench[key] == pytest.approx(statistics.median(rounds))
    if _missing("rejax"):
        assert bench["speedup_vs_rejax_td3"] is None
        assert bench["speedup_vs_rejax_td3_rounds"] is None
    assert bench["command"] == "python benchmarks/speed/run.py --smoke"
    assert isinstance(bench["machine"], str) and "cores" in bench["machine"]
    assert bench["machine_info"]["cores"] >= 1 and bench["machine_info"]["versions"]["jax"]
    text = (out / "bench.md").read_text()
    assert "## Summary" in text and "Memory per run" in text
    assert bench["warm_speedup"] > 0
    # the machine's compile speed beside every config's cold seconds
    compile_cfg = next(iter(bench["sections"]["compile"]["configs"].values()))
    assert compile_cfg["reference_runs"][0] > 0 and compile_cfg["cold_over_reference"] > 0
    # the grid against its own ceiling, both measured in the run
    assert bench["bare_update_limit_steps_per_s"] > 0 and bench["fraction_of_limit"] > 0
    # the TD3 and SAC grids timed in the rounds even with no peer (smoke mode)
    same = bench["sections"]["same"]["ours"]
    assert same["td3_grid"]["steps_per_second"] > 0 and same["sac_grid"]["steps_per_second"] > 0
    for name in ("env_throughput", "sweep_throughput", "same_algorithm", "flops", "memory",
                 "compile_times", "step_profile"):
        assert (out / f"{name}.json").exists() and (out / f"{name}.md").exists()


def _check_gpu_check(out: Path, stdout: str) -> None:
    # the GPU check's code path on the CPU (tiny configs): every section and verdict
    text = (out / "gpu.md").read_text()
    for heading in ("## 1. Agreement", "## 2. Throughput", "## 3. ETA", "## 4. Peak device"):
        assert heading in text
    assert "**Dry run**" in text and "Agree: **yes**" in text
    got = json.loads((out / "gpu.json").read_text())
    # CPU against CPU, same seeds: identical to the bit
    assert all(v == 0.0 for v in got["compare"]["max_rel_diff"].values())
    assert got["compare"]["starts_match_the_sweep"] and got["eta_seconds"] > 0
    assert got["device"]["paper"]["estimate_bytes"] > 0


def _check_checkpoint_cost(out: Path, stdout: str) -> None:
    got = json.loads((out / "checkpoint_cost.json").read_text())
    assert got["runs"] == 1 and got["config"].endswith("tiny.yaml")
    assert got["bytes_per_checkpoint"] > 0 and got["chunk_seconds"] > 0
    assert 0 <= got["fraction_of_run_time"] < 1


def _check_stability_systems(out: Path, stdout: str) -> None:
    run = json.loads((out / "stability_systems" / "extending_pendulum.json").read_text())
    assert run["returncode"] == 0, run.get("error")
    assert "extending_pendulum" in (out / "stability_systems.md").read_text()


def _check_peer_worker(out: Path, stdout: str) -> None:
    # benchlib.serve's protocol: ready, then one measured rate per "go"
    lines = [x for x in stdout.splitlines() if x.startswith("@@")]
    assert lines[0] == "@@ready" and float(lines[1][2:]) > 0, stdout[-2000:]


def _check_contains(file: str, *texts: str) -> Callable[[Path, str], None]:
    def check(out: Path, stdout: str) -> None:
        got = (out / file).read_text()
        for t in texts:
            assert t in got, f"{file}: no {t!r} in\n{got[-2000:]}"
    return check


def _check_measured(file: str, *keys: str) -> Callable[[Path, str], None]:
    """Each ``key``'s row of the ratio table holds a number (not '–')."""
    def check(out: Path, stdout: str) -> None:
        got = (out / file).read_text()
        for k in keys:
            assert re.search(rf"\| `{k}` \| [0-9]", got), f"{file}: no ratio for {k}\n{got}"
    return check


def _smoke(*extra: str) -> tuple[str, ...]:
    return ("--smoke", *extra, "--out", "{out}")


# THE list: every script of benchmarks/ with a __main__, and how it runs in seconds.
SMOKES: dict[str, Smoke] = {
    "benchmarks/speed/ab_chunk.py": Smoke(
        (TINY, "--against", "HEAD", "--repeats", "1", "--out", "{out}"), ("ab_chunk.md",),
        check=_check_contains("ab_chunk.md", "checkout")),
    "benchmarks/speed/checkpoint_cost.py": Smoke(
        ("--config", TINY, "--runs", "1", "--json", "--out", "{out}"),
        ("checkpoint_cost.json",), check=_check_checkpoint_cost),
    "benchmarks/speed/compile_times.py": Smoke(
        _smoke(), ("compile_times.json", "compile_times.md")),
    "benchmarks/speed/env_throughput.py": Smoke(
        _smoke(), ("env_throughput.json", "env_throughput.md"),
        check=_says_skipped("gymnax", "env_throughput.md")),
    "benchmarks/speed/flops.py": Smoke(_smoke(), ("flops.json", "flops.md")),
    "benchmarks/speed/gpu_check.py": Smoke(
        ("--dry-run", "--out", "{out}"), ("gpu.md", "gpu.json"), check=_check_gpu_check,
        env=(("CORERL_JAX_CACHE_DIR", "{out}/cache"),)),
    "benchmarks/speed/gpu_sweep.py": Smoke(
        ("--dry-run", "--out", "{out}"), ("gpu_sweep.md", "results.csv", "meta.json"),
        check=_check_contains("gpu_sweep.md", "| runs x episodes | 6 x 4 |")),
    "benchmarks/speed/loop_kernels.py::env": Smoke(
        ("env", "--out", "{out}"), ("loop_kernels_env.md",),
        check=_says_skipped("gymnax", "loop_kernels_env.md")),
    "benchmarks/speed/loop_kernels.py::ppo": Smoke(
        ("ppo", "--top", "3", "--out", "{out}"), ("loop_kernels_ppo.md",),
        check=_says_skipped("rejax", "loop_kernels_ppo.md")),
    "benchmarks/speed/memory.py": Smoke(_smoke(), ("memory.json", "memory.md")),
    "benchmarks/speed/peers.py::numpy": Smoke(("numpy", "100"), stdin="go\n",
                                        check=_check_peer_worker),
    "benchmarks/speed/peers.py::python_loop": Smoke(("python_loop", "16,16", "20"), stdin="go\n",
                                              check=_check_peer_worker),
    "benchmarks/speed/peers.py::sb3": Smoke(("sb3", "20"), stdin="go\n", check=_check_peer_worker,
                                      peers=("stable_baselines3", "torch", "gymnasium")),
    # the prior's gain comes from the parent (its interpreter may lack corerl_jax's packages)
    "benchmarks/speed/peers.py::sbx": Smoke(("sbx", "20", "1,2,30,4,10"), stdin="go\n",
                                      check=_check_peer_worker,
                                      peers=("sbx", "stable_baselines3", "torch", "gymnasium")),
    "benchmarks/speed/repeatability.py": Smoke(
        ("{benches}/a", "{benches}/b", "--out", "{out}/repeatability.md"),
        ("repeatability.md",),
        check=_check_contains("repeatability.md", "Every ratio within the tolerance")),
    "benchmarks/speed/run.py": Smoke(_smoke(), ("bench.json", "bench.md"), check=_check_run),
    "benchmarks/speed/same_algorithm.py": Smoke(
        _smoke(), ("same_algorithm.json", "same_algorithm.md"),
        # --smoke runs no peer: their rows stay, with the reason, and ours is timed alone
        check=_check_contains("same_algorithm.md", "rejax TD3", "SBX TD3", "rejax SAC",
                              "not run in smoke mode")),
    "benchmarks/speed/startup.py": Smoke(("--rounds", "1", "--out", "{out}"), ("startup.json",)),
    "benchmarks/speed/startup.py::live": Smoke(("--live", TINY, "--chunks", "2", "--out", "{out}"),
                                         ("live_outputs.json",)),
    "benchmarks/speed/step_profile.py": Smoke(_smoke(), ("step_profile.json", "step_profile.md")),
    "benchmarks/speed/sweep_scaling.py": Smoke(
        _smoke(), ("sweep_scaling.json", "sweep_scaling.md")),
    "benchmarks/speed/update_profile.py": Smoke(
        _smoke(), ("update_profile.json", "update_profile.md"),
        # --smoke runs no rejax: its rows stay, with the reason, and ours are timed alone
        check=_all_of(_check_contains("update_profile.md", "our bare vmapped update",
                                      "rejax's bare vmapped update", "not run in smoke mode"),
                      _check_measured("update_profile.md", "fraction_of_limit_td3",
                                      "fraction_of_limit_sac"))),
    "benchmarks/speed/sweep_throughput.py": Smoke(
        _smoke(), ("sweep_throughput.json", "sweep_throughput.md"),
        # --smoke runs no peer: their rows stay, with the reason
        check=_check_contains("sweep_throughput.md", "rejax TD3", "not run in smoke mode")),
    "benchmarks/studies/brax_tasks.py": Smoke(
        ("{sweep}", "--out", "{out}"),
        ("brax_tasks.md", "brax_tasks_cartpole_improvement.png"),
        check=_check_contains("brax_tasks.md", "### cartpole", "Prior alone")),
    "benchmarks/studies/car_prior_table.py": Smoke(
        ("--episodes", "4", "--out", "{out}"), ("car_prior_table.md",),
        check=_check_contains("car_prior_table.md", "| bang_bang | generated |")),
    "benchmarks/studies/lambda_rules.py": Smoke(
        ("--quick", "--out", "{out}/run", "--report", "{out}"),
        ("lambda_rules.md", "lambda_rules.json", "run/results.csv", "run/summary.csv"),
        check=_check_contains("lambda_rules.md", "adaptive_certified", "Studies not yet run")),
    "benchmarks/studies/playground_tasks.py::priors": Smoke(
        ("priors", "--quick", "--out", "{out}"), ("playground_tasks.md",),
        peers=("mujoco_playground",)),
    "benchmarks/studies/playground_tasks.py::sweep": Smoke(
        ("sweep", "{sweep}", "--out", "{out}"),
        ("playground_tasks.md", "playground_tasks_cartpole_improvement.png")),
    "benchmarks/studies/ppo_vs_brax.py": Smoke(
        ("--steps", "2000", "--seeds", "1", "--lams", "0", "--evals", "2",
         "--ours-init-log-std", "0", "--out", "{out}"),
        ("results/ppo_vs_brax.json", "reports/ppo_vs_brax.md", "reports/ppo_vs_brax.png")),
    "benchmarks/studies/prior_table.py": Smoke(
        ("--step", "1", "--lo", "0", "--hi", "1", "--out", "{out}"), ("prior_table.md",),
        check=_check_contains("prior_table.md", "| hinf |", "| lqr |")),
    "benchmarks/studies/reproduce_car_following.py": Smoke(
        ("--smoke", "--data", "generated", "--out", "{out}/runs", "--report", "{out}"),
        ("car_following.md", "car_following_generated_safety.png", "runs/generated/results.csv")),
    "benchmarks/studies/racecar_torcs_transfer.py": Smoke(
        ("--smoke", "--port", "3011", "--startup-wait", "1", "--out", "{out}/run",
         "--report", "{out}"),
        ("racecar_torcs_transfer.md", "run/race.csv", "run/jax_laps.csv"),
        check=_check_contains("racecar_torcs_transfer.md", "| prior | 1 |", "| lam=5 | 2 |"),
        env=(("CORERL_TORCS_COMMAND", f"{sys.executable} -m tests.scr_stub --port 3011"
              " --lap-ticks 40 --grid-ticks 10"),)),
    "benchmarks/studies/reproduce_car_following.py::td3": Smoke(
        ("--smoke", "--config", "configs/car_following_td3_cpu.yaml", "--data", "generated",
         "--seed", "7", "--out", "{out}/runs", "--report", "{out}"),
        ("car_following_td3.md", "runs/td3_generated/results.csv"),
        check=_check_contains("car_following_td3.md", "(from seed 7)", "TD3, lr 0.0001/0.001",
                              "policy delay 2")),
    "benchmarks/studies/reproduce_cartpole_ddpg.py": Smoke(
        ("--config", TINY, "--episodes", "4", "--out", "{out}/run", "--report", "{out}"),
        ("cartpole_ddpg.md", "cartpole_ddpg_improvement.png", "run/results.csv")),
    "benchmarks/studies/reproduce_cartpole_ppo_trpo.py": Smoke(
        ("--smoke", "--out", "{out}/runs", "--report", "{out}"),
        ("cartpole_ppo_trpo.md", "cartpole_ppo_improvement.png",
         "cartpole_trpo_improvement.png")),
    "benchmarks/studies/reproduce_loop_options.py": Smoke(
        ("--smoke", "--out", "{out}/runs", "--report", "{out}"),
        ("ddpg_loop_options.md", "ddpg_loop_options_reference_lambda.png")),
    "benchmarks/studies/reproduce_prior_quality.py": Smoke(
        ("--smoke", "--errors", "0.3,0.6", "--out", "{out}/run", "--report", "{out}"),
        ("prior_quality.md", "prior_quality_heatmap.png", "run/results.csv")),
    "benchmarks/studies/reproduce_racecar.py": Smoke(
        ("--smoke", "--out", "{out}/run", "--report", "{out}"),
        ("racecar.md", "run/results.csv")),
    "benchmarks/studies/reproduce_stability.py": Smoke(
        ("--results", "{sweep}", "--out", "{out}/run", "--report", "{out}"),
        ("stability.md", "stability.png", "variance_scaling.png")),
    "benchmarks/studies/td3_sac_vs_rejax.py": Smoke(
        ("--quick", "--out", "{out}"),
        ("results/td3_sac_vs_rejax.json", "reports/td3_sac_vs_rejax.md"),
        check=_all_of(_says_skipped("rejax", "reports/td3_sac_vs_rejax.md"),
                      _says_skipped("gymnax", "reports/td3_sac_vs_rejax.md"))),
    "benchmarks/studies/stability_systems.py": Smoke(
        ("--only", "extending_pendulum", "--lams", "4", "--out", "{out}"),
        ("stability_systems.md",), check=_check_stability_systems),
}


def scripts_with_a_main(root: Path = ROOT) -> set[str]:
    """Every ``benchmarks/**/*.py`` that runs as a script, relative to ``root``."""
    return {p.relative_to(root).as_posix() for p in sorted((root / "benchmarks").rglob("*.py"))
            if MAIN.search(p.read_text())}


def test_every_benchmark_script_has_a_smoke_run():
    listed = {key.split("::")[0] for key in SMOKES}
    missing = sorted(scripts_with_a_main() - listed)
    assert not missing, (f"benchmarks without a smoke run: {missing}; add one to SMOKES in"
                         " tests/test_benchmark_scripts.py")
    gone = sorted(key for key in listed if not (ROOT / key).is_file())
    assert not gone, f"SMOKES lists scripts that do not exist: {gone}"


def test_the_script_list_finds_a_new_script(tmp_path):
    (tmp_path / "benchmarks" / "speed").mkdir(parents=True)
    (tmp_path / "benchmarks" / "speed" / "new.py").write_text(
        'def main():\n    pass\n\n\nif __name__ == "__main__":\n    main()\n')
    (tmp_path / "benchmarks" / "lib.py").write_text('"""no ``if __name__ == "__main__"``"""\n')
    assert scripts_with_a_main(tmp_path) == {"benchmarks/speed/new.py"}


def _parses(path: Path) -> None:
    """The file is what its suffix says, and not empty."""
    data = path.read_bytes()
    assert data, f"{path}: empty"
    if path.suffix == ".json":
        assert json.loads(data) not in (None, {}, []), path
    elif path.suffix == ".png":
        assert data.startswith(b"\x89PNG\r\n\x1a\n"), f"{path}: not a PNG"
    elif path.suffix == ".csv":
        rows = [r.split(",") for r in data.decode().splitlines()]
        assert len(rows) >= 2 and len({len(r) for r in rows}) == 1, path
    elif path.suffix == ".md":
        assert data.decode().strip(), path


@pytest.fixture(scope="session")
def tiny_sweep(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("tiny_sweep") / "sweep"
    r = subprocess.run([sys.executable, "-m", "corerl_jax.sweep", TINY, "--out", str(out),
                        "--no-progress"], cwd=ROOT, env=_env(),
                       capture_output=True, text=True, timeout=600, check=False)
    assert r.returncode == 0, r.stderr[-3000:]
    return out


@pytest.fixture
def two_benches(tmp_path) -> Path:
    """Two runs' ``bench.json`` with every headline key, their ratios 5 % apart."""
    sys.path.insert(0, str(ROOT))
    from benchmarks.speed import benchlib

    for name, scale in (("a", 1.0), ("b", 1.05)):
        bench = {"command": "python benchmarks/speed/run.py --smoke", "machine": "m",
                 "load_average_start": [1.0], "load_average_end": [1.0],
                 "seconds": {"total": 60.0}}
        for key, *_ in benchlib.HEADLINE_KEYS:
            bench.update({key: 2.0 * scale, f"{key}_rounds": [2.0 * scale] * 3,
                          f"{key}_spread": [2.0 * scale] * 2})
        (tmp_path / "benches" / name).mkdir(parents=True)
        (tmp_path / "benches" / name / "bench.json").write_text(json.dumps(bench))
    return tmp_path / "benches"


def _env(**extra: str) -> dict:
    # as a user's shell: without the test session's XLA_FLAGS and jax's log level
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "TF_CPP_MIN_LOG_LEVEL")}
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT), *filter(None, [env.get("PYTHONPATH")])])
    return {**env, **extra}


def _committed_outputs() -> dict[str, float]:
    return {str(p): p.stat().st_mtime for d in ("reports", "results")
            for p in (ROOT / "benchmarks" / d).rglob("*") if p.is_file()}


@pytest.mark.bench
@pytest.mark.parametrize("key", sorted(SMOKES))
def test_benchmark_script_smoke_run(key, tmp_path, request):
    smoke, script = SMOKES[key], key.split("::")[0]
    out = tmp_path / "out"
    out.mkdir()
    subs = {"out": str(out)}
    if any("{sweep}" in a for a in smoke.args):
        subs["sweep"] = str(request.getfixturevalue("tiny_sweep"))
    if any("{benches}" in a for a in smoke.args):
        subs["benches"] = str(request.getfixturevalue("two_benches"))
    if script == "benchmarks/speed/ab_chunk.py" and subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True, check=False).returncode:
        pytest.skip("not a git checkout: ab_chunk.py compares against a git revision")
    before = _committed_outputs()
    r = subprocess.run([sys.executable, script, *(a.format(**subs) for a in smoke.args)],
                       cwd=ROOT, env=_env(**{k: v.format(**subs) for k, v in smoke.env}),
                       input=smoke.stdin, capture_output=True, text=True, timeout=900,
                       check=False)
    log = f"{' '.join(r.args[1:])}\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    missing = _missing(*smoke.peers)
    if missing:  # a run of the peer alone: it must say why it cannot run
        assert r.returncode != 0 and "not installed" in r.stderr, log
        pytest.skip(f"{', '.join(missing)} not installed (the [bench] or [playground] extra)")
    assert r.returncode == 0, log
    for name in smoke.outputs:
        assert (out / name).is_file(), f"{name} not written\n{log}"
        _parses(out / name)
    if smoke.check:
        smoke.check(out, r.stdout)
    assert _committed_outputs() == before, "wrote into benchmarks/reports or results"
