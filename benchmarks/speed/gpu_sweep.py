"""(5) The paper-scale cartpole DDPG sweep on a GPU, as one command with a time limit.

    pip install -e ".[cuda]"
    python benchmarks/speed/gpu_sweep.py [--time-limit 3600] [--out runs/gpu_sweep] [--resume]

``configs/cartpole_ddpg.yaml`` (400-300 networks, buffer 1e6, batch 64, 1500 episodes of
100 steps) with 8 seeds x 8 variants (lambda in {0, 1, 2, 4, 8, 16, 32} + adaptive): 64
runs, 9.6 M env steps and gradient steps, ONE compiled program. It runs
``python -m corerl_jax.sweep`` in a subprocess; at the time limit it sends SIGINT, so the
sweep checkpoints at the next chunk boundary and stops (``--resume`` goes on from there).
At the end it prints a short table: device, compile and run time, env steps/s and, when
complete, the final improvement over the prior per variant (mean +- std over seeds).
Without a GPU it refuses unless ``--allow-cpu`` (on 2 CPU cores it would take days). The
table is also written to ``OUT/gpu_sweep.md``. ``--dry-run`` runs the same code on the CPU
with the tests' tiny config (2 seeds x lambda in {0, 4} + adaptive, 1-episode chunks):
seconds, to check the script, not the GPU.
"""

from __future__ import annotations

import argparse
import json
import signal
import subprocess
import sys
import time
from pathlib import Path

if __name__ == "__main__":  # run as a file: import `benchmarks` from the repo root
    sys.path.insert(0, str(Path(__file__).resolve().parents[2]))

from benchmarks.common import ROOT

CONFIG = "configs/cartpole_ddpg.yaml"
SEEDS, LAMS = 8, "0,1,2,4,8,16,32"  # + adaptive = 8 variants
CHUNK = 25  # episodes per compiled call (the config's)
# --dry-run: (config, seeds, lams, chunk) of the tests' tiny sweep
DRY_RUN = ("tests/configs/tiny.yaml", 2, "0,4", 1)


def has_gpu() -> bool:
    code = "import jax; print(any(d.platform == 'gpu' for d in jax.devices()))"
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=False)
    return r.stdout.strip().endswith("True")


def table(out: Path, elapsed: float, episodes: int, complete: bool,
          grid: tuple = (CONFIG, SEEDS, LAMS, CHUNK)) -> str:
    from corerl_jax.outputs import results, stats
    from corerl_jax.runtime import checkpoint

    _, seeds, lams, chunk = grid
    runs = seeds * (len(lams.split(",")) + 1)
    lines = ["| quantity | value |", "|---|---:|"]
    meta_path = out / "meta.json"
    if complete and meta_path.exists():
        meta = json.loads(meta_path.read_text())
        sw = meta["config"]["sweep"]
        runs, episodes = sw["seeds"] * (len(sw["lams"]) + bool(sw["adaptive"])), sw["episodes"]
        dev = meta["device"]
        lines += [f"| device | {dev['kind']} x {dev['used']} |",
                  f"| runs x episodes | {runs} x {episodes} |",
                  f"| compile s | {meta['compile_seconds']:.1f} |",
                  f"| run s | {meta['run_seconds']:.1f} |",
                  f"| env steps/s (all runs, incl. learning) | "
                  f"{meta['env_steps_per_second']:,.0f} |"]
        summary = stats.summarize(results.read_csv(out / "results.csv"))
        text = "\n".join(lines) + "\n\n" + stats.summary_markdown(summary)
    else:
        done = (checkpoint.latest_step(out) or 0) * chunk
        lines += [f"| runs | {runs} |", f"| episodes done (checkpointed) | {done} of {episodes} |",
                  f"| wall s (incl. compile) | {elapsed:.0f} |",
                  f"| env steps/s (incl. compile) |"
                  f" {runs * done * 100 / max(elapsed, 1e-9):,.0f} |"]
        text = "\n".join(lines) + "\n\nstopped at the time limit; continue with --resume"
    return text


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--time-limit", type=float, default=3600.0, help="seconds (default 3600)")
    p.add_argument("--out", type=Path, default=ROOT / "runs" / "gpu_sweep")
    p.add_argument("--episodes", type=int, default=1500)
    p.add_argument("--resume", action="store_true", help="continue a stopped sweep in --out")
    p.add_argument("--allow-cpu", action="store_true", help="run even without a GPU")
    p.add_argument("--dry-run", action="store_true", help="the tests' tiny sweep on the CPU"
                   " (seconds; checks the script)")
    args = p.parse_args(argv)
    grid = DRY_RUN if args.dry_run else (CONFIG, SEEDS, LAMS, CHUNK)
    config, seeds, lams, chunk = grid
    if args.dry_run:
        args.episodes = min(args.episodes, 4)
    elif not args.allow_cpu and not has_gpu():
        print("error: no GPU visible to jax (pip install -e '.[cuda]'); this sweep is meant for"
              " a GPU (--allow-cpu to run it anyway)", file=sys.stderr)
        return 2
    cmd = [sys.executable, "-m", "corerl_jax.sweep", config, "--seeds", str(seeds), "--lams",
           lams, "--adaptive", "--episodes", str(args.episodes), "--chunk-episodes", str(chunk),
           "--out", str(args.out), "--no-progress", "--resume" if args.resume else "--overwrite"]
    print(" ".join(cmd[1:]), flush=True)
    t0 = time.monotonic()
    proc = subprocess.Popen(cmd, cwd=ROOT)
    try:
        proc.wait(timeout=args.time_limit)
    except subprocess.TimeoutExpired:
        print(f"time limit of {args.time_limit:.0f} s: stopping at the next chunk", flush=True)
        proc.send_signal(signal.SIGINT)
        proc.wait()
    elapsed = time.monotonic() - t0
    complete = proc.returncode == 0
    if proc.returncode not in (0, 130):
        print(f"error: the sweep failed (exit code {proc.returncode})", file=sys.stderr)
        return proc.returncode
    text = table(args.out, elapsed, args.episodes, complete, grid)
    (args.out / "gpu_sweep.md").write_text(text + "\n")
    print("\n" + text)
    return 0 if complete else 130


if __name__ == "__main__":
    sys.exit(main())
