"""Kernels per loop iteration: our PPO grid's chunk against rejax PPO's train, or our
cartpole against gymnax's at batch 1, counted in the compiled programs.

    python benchmarks/speed/loop_kernels.py ppo      # our 36-run PPO chunk vs rejax PPO (36 seeds)
    python benchmarks/speed/loop_kernels.py env      # the env loops of env_throughput.py, batch 1

At these sizes (64-64 networks, minibatches of 32, 18 runs per device) a step costs
about what its kernels cost to launch, not what they compute, so the kernels in each
loop body times the loop's trip count say where the time goes, and they do not drift
with the machine's load as timings do. Prints, per ``while`` loop: its trip count, its
body's kernels (fusions, dots, custom calls) and the body's first op name; with
``--top N``, the N op names with the most kernels in the longest-running body. A peer that
is not installed (rejax, gymnax: the ``[bench]`` extra) is skipped with the reason, ours
still counted; ``--out DIR`` also writes what is printed to ``DIR/loop_kernels_<what>.md``.
"""

from __future__ import annotations

import sys
from pathlib import Path

if __name__ == "__main__":  # run as a file: import `benchmarks` from the repo root
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from corerl_jax.runtime.hostdevices import configure_host_devices

configure_host_devices([])  # one XLA device per core, as the sweep (before jax)

import argparse  # noqa: E402
import re  # noqa: E402
from collections import Counter  # noqa: E402

import numpy as np  # noqa: E402

from benchmarks import common  # noqa: E402
from benchmarks.speed import benchlib  # noqa: E402

_KERNEL = re.compile(r" (fusion|dot|custom-call)\(")


def computations(hlo_text: str) -> dict[str, str]:
    """The named computations of a compiled program's HLO text, name -> text."""
    out = {}
    for block in re.split(r"\n\n", hlo_text):
        m = re.match(r"(?:ENTRY )?%(\S+)", block.strip())
        if m:
            out[m.group(1)] = block
    return out


def kernels(block: str) -> int:
    return sum(bool(_KERNEL.search(line)) for line in block.splitlines() if " = " in line)


def loops(hlo_text: str) -> list[dict]:
    """Every ``while`` of the program: ``{body, trips (None: unknown), kernels, name}``."""
    comps = computations(hlo_text)
    out = []
    for block in comps.values():
        for line in block.splitlines():
            if " while(" not in line:
                continue
            body = re.search(r"body=%([\w.\-]+)", line).group(1)
            trips = re.search(r'"known_trip_count":\{"n":"(\d+)"', line)
            names = re.findall(r'op_name="([^"]+)"', comps.get(body, ""))
            out.append({"body": body, "trips": int(trips.group(1)) if trips else None,
                        "kernels": kernels(comps.get(body, "")),
                        "name": names[0] if names else "?"})
    return out


def kernels_by_name(hlo_text: str, body: str, top: int) -> list[tuple[str, int]]:
    """The ``top`` op names (after the last loop scope) with the most kernels in ``body``."""
    c: Counter = Counter()
    for line in computations(hlo_text).get(body, "").splitlines():
        if " = " in line and _KERNEL.search(line):
            m = re.search(r'op_name="([^"]+)"', line)
            c[re.sub(r".*while/body/(closed_call/)?", "", m.group(1))[:70] if m else "?"] += 1
    return c.most_common(top)


def _ppo_programs() -> dict[str, str | benchlib.Skipped]:
    import jax

    from benchmarks.speed import peers
    from benchmarks.speed import sweep_throughput as st
    from corerl_jax import sweep as sweep_lib

    cfg = st.load_config("ppo")
    g = st.grid(cfg, st.REFERENCE_GRID)
    C = st.chunk_episodes(g.agent, "ppo", "quick")
    data = sweep_lib.to_devices(g.prog.env_data, g.prog.replicated)
    ours = g.prog.chunk.lower(g.init_state(), g.hp, g.prior, np.arange(C, dtype=np.int32),
                              np.int32(10_000), data).compile().as_text()
    try:
        rejax = benchlib.need("rejax")
    except benchlib.Skipped as e:
        return {"ours": ours, "rejax": e}
    env = peers.gymnax_cartpole()
    algo = rejax.PPO.create(env=env, env_params=env.default_params, total_timesteps=960,
                            eval_freq=960, skip_initial_evaluation=True, num_envs=10,
                            num_steps=96, num_minibatches=30, num_epochs=10, learning_rate=1e-3,
                            gamma=0.98, gae_lambda=0.95, clip_eps=0.2,
                            agent_kwargs={"activation": "tanh", "hidden_layer_sizes": (64, 64)})
    algo = algo.replace(eval_callback=peers._no_eval)
    keys = jax.random.split(jax.random.PRNGKey(0), st.REFERENCE_GRID)
    state = jax.jit(jax.vmap(algo.init_state))(keys)
    theirs = jax.jit(jax.vmap(lambda ts: algo.train(train_state=ts)[0])).lower(state)
    return {"ours": ours, "rejax": theirs.compile().as_text()}


def _env_programs() -> dict[str, str | benchlib.Skipped]:
    from benchmarks.speed import env_throughput as et

    ours = et.ours(1, 1000)[1]["compiled"].as_text()
    try:
        return {"ours": ours, "gymnax": et.gymnax(1, 1000)[1]["compiled"].as_text()}
    except benchlib.Skipped as e:
        return {"ours": ours, "gymnax": e}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("what", choices=("ppo", "env"))
    p.add_argument("--top", type=int, default=12, metavar="N")
    p.add_argument("--out", type=Path, help="also write what is printed here")
    args = p.parse_args(argv)
    with common.tee(args.out, f"loop_kernels_{args.what}.md"):
        show(_ppo_programs() if args.what == "ppo" else _env_programs(), args.top)
    return 0


def show(programs: dict, top: int) -> None:
    """Per side: the program's kernels, each loop's, and the top op names of the biggest."""
    for side, text in programs.items():
        if isinstance(text, benchlib.Skipped):
            print(f"{side}: skipped ({text})")
            continue
        ls = loops(text)
        print(f"{side}: {kernels(text)} kernels in the program")
        for loop in ls:
            trips = "?" if loop["trips"] is None else loop["trips"]
            print(f"  loop x{trips:>5}  {loop['kernels']:4d} kernels  {loop['name'][:90]}")
        known = [x for x in ls if x["trips"]]
        if known and top > 0:
            big = max(known, key=lambda x: x["kernels"] * x["trips"])
            print(f"  in the loop of {big['kernels']} kernels x {big['trips']}:")
            for name, n in kernels_by_name(text, big["body"], top):
                print(f"    {n:4d}  {name}")


if __name__ == "__main__":
    sys.exit(main())
