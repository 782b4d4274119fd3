"""One config's chunk program, this checkout against a git revision, alternating in ONE process.

    python benchmarks/speed/ab_chunk.py configs/cartpole_ppo_cpu.yaml --against HEAD~3 [--repeats 6]

On a shared 2-core machine the speed drifts by more than 5 % between two processes, and
by up to 2.7x within half an hour, so two separate runs cannot show a 5 % change. This
script exports ``corerl_jax/`` and ``envs_jax/`` of the revision (``git archive``) into a
scratch folder as ``corerl_jax_base`` and ``envs_jax_base`` (their imports renamed),
builds both chunk programs for the same config, grid and chunk, and then alternates, the
order flipped every round: their XLA compiles (each with its own inert compile option, so
no cache serves it), then their chunk runs (after one warm-up chunk each, which also
fills the replay buffers). It prints the medians, the median of the per-round ratios
(this checkout over the revision), and whether the warm-up chunk's metrics are bit for
bit the same. Both programs run on the sweep's devices (one per core, as the CLI).

It also prints each compiled program's size (:func:`hlo_size`): its XLA kernels and
instructions, which do not drift with the machine, and, with ``--where N``, the N
named-scope groups of the checkout's program with the most instructions. Cold compile
seconds roughly follow the instructions (the racecar chunk without its range finders:
21 % fewer instructions, 18-20 % less compile), so a change that moves them is worth
timing; one that does not seldom is. The groups show what XLA:CPU copied into several
kernels (a random draw recomputed in each kernel that reads it showed as a group of
``jit(_uniform)`` instructions several times the size of one draw).
"""

from __future__ import annotations

import sys
from pathlib import Path

if __name__ == "__main__":  # run as a file: import `benchmarks` from the repo root
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from corerl_jax.runtime.hostdevices import configure_host_devices

configure_host_devices([])  # one XLA device per core, as the CLI, before jax is imported

import argparse  # noqa: E402
import contextlib  # noqa: E402
import dataclasses  # noqa: E402
import hashlib  # noqa: E402
import importlib  # noqa: E402
import io  # noqa: E402
import itertools  # noqa: E402
import os  # noqa: E402
import re  # noqa: E402
import resource  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import tarfile  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402

import jax  # noqa: E402
import numpy as np  # noqa: E402

from benchmarks import common  # noqa: E402

PACKAGES = ("corerl_jax", "envs_jax")
SUFFIX = "_base"
_INERT = itertools.count()


def export_revision(rev: str, dest: Path) -> None:
    """``corerl_jax/`` and ``envs_jax/`` at ``rev`` as ``<name>_base/`` under ``dest``,
    every mention of the two package names in their Python files renamed alike."""
    res = subprocess.run(["git", "archive", rev, *PACKAGES], cwd=common.ROOT,
                         capture_output=True, check=False)
    if res.returncode != 0:
        raise SystemExit(f"--against {rev}: git archive failed: {res.stderr.decode()[-500:]}")
    names = re.compile(r"\b(" + "|".join(PACKAGES) + r")\b")
    with tarfile.open(fileobj=io.BytesIO(res.stdout)) as tar:
        for member in tar.getmembers():
            if not member.isfile():
                continue
            top, _, rest = member.name.partition("/")
            path = dest / (top + SUFFIX) / rest
            path.parent.mkdir(parents=True, exist_ok=True)
            data = tar.extractfile(member).read()
            if member.name.endswith(".py"):
                data = names.sub(lambda m: m.group(1) + SUFFIX, data.decode()).encode()
            path.write_bytes(data)


@dataclasses.dataclass
class Side:
    """One version's chunk program, lowered, and what it runs on."""

    name: str
    lowered: object
    state: object
    args: tuple
    compiled: object = None


def build(package: str, config_path: Path, name: str) -> Side:
    """The chunk program of ``config_path`` built by ``package`` (its own sweep code)."""
    sweep = importlib.import_module(f"{package}.sweep")
    config = importlib.import_module(f"{package}.config")
    grid = importlib.import_module(f"{package}.grid")
    lowering = contextlib.nullcontext  # a revision before it: jax's own lowering
    for where in ("runtime.cpu_lowering", "cpu_lowering"):  # its path now, then before
        try:
            lowering = importlib.import_module(f"{package}.{where}").unrolled_threefry
            break
        except (ImportError, AttributeError):
            pass
    cfg = config.validate(config.load(config_path))
    env = sweep.make_env(cfg)
    make_priors = getattr(sweep, "make_priors", None)  # absent before prior.* axes
    if make_priors is not None and make_priors(cfg, env, grid.axis_points(cfg)) is not None:
        raise SystemExit(f"{config_path}: a prior.* axis (one prior per run) is not supported"
                         " here; use a config without one")
    prior, agent = sweep.make_prior(cfg, env), sweep.make_agent(cfg, env)
    plan = sweep.make_plan(cfg, agent)
    hp = grid.pad(grid.hparams(cfg, plan.variants), plan.n_padded)
    seeds = grid.pad(grid.seed_indices(cfg, len(plan.points) * len(plan.variants)),
                     plan.n_padded)
    prog = sweep.compile_sweep(agent, plan.n_devices)
    shared = lambda x: sweep.to_devices(x, prog.replicated)  # noqa: E731
    hp, seeds = sweep.to_devices(hp, prog.sharding), sweep.to_devices(seeds, prog.sharding)
    chunk = min(cfg.sweep.chunk_episodes, cfg.sweep.episodes)
    with lowering():
        state = prog.init(shared(np.uint32(cfg.sweep.seed)), seeds, hp)
        args = (hp, shared(prior), shared(np.arange(chunk, dtype=np.int32)),
                shared(np.int32(cfg.sweep.episodes)), shared(prog.env_data))
        lowered = prog.chunk.lower(state, *args)
    return Side(name, lowered, state, args)


_NOT_COUNTED = re.compile(r" (parameter|constant|get-tuple-element|bitcast|tuple)\(")


def hlo_size(hlo_text: str) -> dict:
    """``{kernels, instructions}`` of a compiled program's HLO text: its fusions, and its
    instructions other than parameters, constants, tuples and bitcasts (fused ones
    included: those are what XLA emits code for)."""
    lines = [line for line in hlo_text.splitlines() if " = " in line]
    return {"kernels": sum(" fusion(" in line for line in lines),
            "instructions": sum(not _NOT_COUNTED.search(line) for line in lines)}


def instructions_by_scope(hlo_text: str, top: int = 12) -> list[tuple[str, int]]:
    """The ``top`` groups of counted instructions by their op name (the jax named scope
    inside the program, cut after its first ``jit(...)`` call or at 100 characters), most
    first."""
    groups: dict[str, int] = {}
    for line in hlo_text.splitlines():
        if " = " not in line or _NOT_COUNTED.search(line):
            continue
        m = re.search(r'op_name="([^"]+)"', line)
        name = m.group(1) if m else "?"
        name = re.sub(r"^jit\([^)]*\)/(vmap\(\)/)?", "", name)  # the program's own
        name = re.sub(r"(jit\([^)]*\)).*", r"\1", name)[:100]
        groups[name] = groups.get(name, 0) + 1
    return sorted(groups.items(), key=lambda kv: -kv[1])[:top]


def _timed(fn, wait=jax.block_until_ready):
    """``(result, wall seconds, CPU seconds of this process)`` of ``wait(fn())``."""
    r0, t0 = resource.getrusage(resource.RUSAGE_SELF), time.perf_counter()
    out = wait(fn())
    wall, r1 = time.perf_counter() - t0, resource.getrusage(resource.RUSAGE_SELF)
    return out, wall, (r1.ru_utime + r1.ru_stime) - (r0.ru_utime + r0.ru_stime)


def _digest(tree) -> str:
    h = hashlib.sha256()
    for leaf in jax.tree.leaves(tree):
        h.update(np.asarray(leaf).tobytes())
    return h.hexdigest()[:12]


def compare(sides: list[Side], repeats: int) -> dict:
    """Alternating compiles, then alternating chunk runs: ``{phase: {name: [(wall, cpu)]}}``
    and the warm-up chunk's metric digests."""
    times = {"compile": {s.name: [] for s in sides}, "run": {s.name: [] for s in sides}}
    for r in range(repeats):
        for side in sides if r % 2 == 0 else sides[::-1]:
            options = {"xla_cpu_collective_timeout_seconds": 4000 + next(_INERT)}
            compiled, wall, cpu = _timed(lambda s=side, o=options: s.lowered.compile(
                compiler_options=o), wait=lambda c: c)
            if side.compiled is None:
                side.compiled = compiled
            times["compile"][side.name].append((wall, cpu))
            print(f"  compile {side.name}: {wall:.2f} s", flush=True)
    sizes = {side.name: hlo_size(side.compiled.as_text()) for side in sides}
    digests = {}
    for side in sides:  # warm-up chunk: fills the buffers; its metrics are compared
        side.state, metrics = side.compiled(side.state, *side.args)
        digests[side.name] = _digest(metrics)
    for r in range(repeats):
        for side in sides if r % 2 == 0 else sides[::-1]:
            (side.state, _), wall, cpu = _timed(lambda s=side: s.compiled(s.state, *s.args))
            times["run"][side.name].append((wall, cpu))
            print(f"  chunk {side.name}: {wall:.2f} s wall, {cpu:.2f} s CPU", flush=True)
    return {"times": times, "digests": digests, "sizes": sizes}


def report(result: dict, base: str, new: str) -> str:
    lines = []
    for phase, by_side in result["times"].items():
        for k, what in ((0, "wall"), (1, "CPU")):
            b, n = ([x[k] for x in by_side[s]] for s in (base, new))
            ratio = statistics.median(y / x for x, y in zip(b, n, strict=True))
            lines.append(f"{phase:8s} {what:4s}: {base} median {statistics.median(b):.2f} s,"
                         f" {new} median {statistics.median(n):.2f} s;"
                         f" {new} / {base}, median of the rounds: {ratio:.3f}")
    for name in (base, new):
        size = result["sizes"][name]
        lines.append(f"program  size: {name} {size['kernels']} kernels,"
                     f" {size['instructions']} instructions")
    d = result["digests"]
    same = d[base] == d[new]
    lines.append(f"warm-up chunk metrics: {'bit for bit the same' if same else 'DIFFERENT'}"
                 f" ({base} {d[base]}, {new} {d[new]})")
    return "\n".join(lines)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("config", type=Path)
    p.add_argument("--against", required=True, help="a git revision (commit, branch, HEAD~N)")
    p.add_argument("--repeats", type=int, default=6, help="rounds of each phase (default 6)")
    p.add_argument("--where", type=int, default=0, metavar="N",
                   help="also print the N op-name groups of this checkout's program with"
                        " the most instructions")
    p.add_argument("--out", type=Path, help="also write what is printed to OUT/ab_chunk.md")
    args = p.parse_args(argv)
    if args.repeats < 1:
        p.error(f"--repeats: expected at least 1, got {args.repeats}")
    if not args.config.is_file():
        p.error(f"config: no file {args.config}")
    with (tempfile.TemporaryDirectory(prefix="corerl-ab-") as tmp,
          common.tee(args.out, "ab_chunk.md")):
        export_revision(args.against, Path(tmp))
        sys.path.insert(0, tmp)
        base, new = f"{args.against}", "checkout"
        sides = [build(f"corerl_jax{SUFFIX}", args.config, base),
                 build("corerl_jax", args.config, new)]
        print(f"{args.config.name}: {args.repeats} alternating rounds; load average"
              f" {os.getloadavg()[0]:.1f}", flush=True)
        print(report(compare(sides, args.repeats), base, new))
        if args.where > 0:
            print(f"{new}: instructions by op name (top {args.where})")
            for name, n in instructions_by_scope(sides[1].compiled.as_text(), args.where):
                print(f"  {n:6d}  {name}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
