r"""Tables of benchmarks/reports/playground_tasks.md (MuJoCo Playground's dm_control tasks).

Needs the optional extra (``pip install -e ".[playground]"``).

    python benchmarks/studies/playground_tasks.py priors
    python -m corerl_jax.sweep configs/playground_cartpole_balance_ddpg_cpu.yaml \
        --out runs/playground_cartpole_balance
    python benchmarks/studies/playground_tasks.py sweep runs/playground_cartpole_balance

``priors`` synthesizes LQR (and H-infinity) priors with ``priors.from_sim.synthesize`` on
each task, at the upright equilibrium, from crude models with several model errors, and
prints whether each stabilizes the TRUE simulator from the task's own initial
distribution; then the same for the pendulum's energy swing-up + LQR prior
(``priors.swingup``). ``sweep`` prints a sweep's section as
``benchmarks/studies/brax_tasks.py`` does and copies its figures to
``benchmarks/reports/playground_tasks_<env>_*.png``. ``--out DIR`` writes
``DIR/playground_tasks.md`` (what is printed) and puts the figures there; ``--quick`` checks
one design per table on a few states (seconds per task, the numbers mean little).
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

if __name__ == "__main__":  # run as a file: import `benchmarks` from the repo root
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

import numpy as np

import envs_jax
from benchmarks import common
from benchmarks.studies.brax_tasks import section
from corerl_jax.priors import from_sim, swingup

EPISODE_STEPS = 200  # as the CPU config: 2 s (cartpole, acrobot) or 4 s (pendulum)
# (task, kind, model errors): the balance task at the paper's error and below; the
# swing-up tasks on the exact model too, to show that no linear prior swings up.
DESIGNS = [
    ("playground_cartpole_balance", "lqr", (0.0, 0.3, 0.6, 1.0)),
    ("playground_cartpole_balance", "hinf", (0.3, 0.6)),
    ("playground_cartpole_swingup", "lqr", (0.0, 0.6)),
    ("playground_pendulum_swingup", "lqr", (0.0, 0.6)),
    ("playground_acrobot_swingup", "lqr", (0.0, 0.6)),
]


def prior_table(check_states: int = 64, designs=DESIGNS) -> str:
    """Markdown: one row per (task, kind, model error), the check on the true simulator."""
    rows = ["| task | prior | model error | open-loop radius | crude closed loop |"
            f" true closed loop | converge / terminate (of {check_states}, 5 episodes) |"
            f" prior return / {EPISODE_STEPS} steps | seconds |",
            "|:---|:---|---:|---:|---:|---:|:---|---:|---:|"]
    for name, kind, errors in designs:
        env = envs_jax.make(name, episode_steps=EPISODE_STEPS)
        upright = {"state": np.zeros(env.physical_state_size)}
        eq = None if name.endswith("balance") else upright
        for me in errors:
            t = time.perf_counter()
            try:
                d = from_sim.synthesize(env, kind, model_error=me, equilibrium=eq,
                                        check_states=check_states)
            except ValueError as e:  # e.g. no admissible H-infinity level
                rows.append(f"| {name} | {kind} | {me} | | | | synthesis fails: {e} | | |")
                continue
            r = d.report
            rows.append(
                f"| {name} | {kind} | {me} | {d.open_loop_radius:.4f} | {d.crude_radius:.4f}"
                f" | {r.closed_loop_radius:.4f} | {r.n_converged} / {r.n_terminated}"
                f" ({'stabilizes' if r.ok else 'does not'}) | {r.mean_return:.1f}"
                f" | {time.perf_counter() - t:.0f} |")
            print(rows[-1], file=sys.stderr, flush=True)
    return "\n".join(rows)


SWINGUP_ERRORS = (0.0, 0.1, 0.2, 0.3, 0.6)


def swingup_table(check_states: int = 64, errors=SWINGUP_ERRORS) -> str:
    """Markdown: the pendulum's energy swing-up + LQR prior per model error."""
    rows = [f"| model error | upright and at rest after 5 episodes (of {check_states}) |"
            f" prior return / {EPISODE_STEPS} steps | seconds |", "|---:|:---|---:|---:|"]
    env = envs_jax.make("playground_pendulum_swingup", episode_steps=EPISODE_STEPS)
    for me in errors:
        t = time.perf_counter()
        _, r = swingup.design(env, model_error=me, check_states=check_states)
        rows.append(f"| {me} | {r.n_upright} ({'swings up' if r.ok else 'does not'}) |"
                    f" {r.mean_return:.1f} | {time.perf_counter() - t:.0f} |")
        print(rows[-1], file=sys.stderr, flush=True)
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    """``priors`` or ``sweep RUN_DIR...``: print the report's markdown."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("what", choices=["priors", "sweep"])
    ap.add_argument("run_dirs", nargs="*", type=Path)
    ap.add_argument("--out", type=Path, help="playground_tasks.md and the figures go here")
    ap.add_argument("--quick", action="store_true", help="priors: one design per table,"
                    " checked on 8 states")
    args = ap.parse_args(argv)
    with common.tee(args.out, "playground_tasks.md"):
        if args.what == "priors":
            states = 8 if args.quick else 64
            print(prior_table(states, DESIGNS[:1] if args.quick else DESIGNS))
            print()
            print(swingup_table(states, (0.0,) if args.quick else SWINGUP_ERRORS))
        else:
            for d in args.run_dirs:
                print(section(d, prefix="playground_tasks", out=args.out or common.REPORTS))
                print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
