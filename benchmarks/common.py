"""What the studies and the speed measurements share: the folders they write to, printing
a report into a file as well, and a config cut to smoke size.

Imports nothing from ``benchmarks.studies`` or ``benchmarks.speed`` (both import it), and
nothing heavy at import time (a script imports it before it sets up jax's devices).
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]  # the repository root
REPORTS = ROOT / "benchmarks" / "reports"  # the studies' reports and figures
RESULTS = ROOT / "benchmarks" / "results"  # the speed measurements' JSON and tables


class tee:  # noqa: N801  (used as `with tee(...)`, like a function)
    """Print as usual and, given a folder, also keep what was printed in ``out / name``:
    the scripts that print their report can write it where the caller asks."""

    def __init__(self, out: Path | None, name: str):
        self.path = None if out is None else Path(out) / name
        self.parts: list[str] = []

    def write(self, text: str) -> int:
        self.parts.append(text)
        return self.stdout.write(text)

    def flush(self) -> None:
        self.stdout.flush()

    def __enter__(self):
        self.stdout, sys.stdout = sys.stdout, self
        return self

    def __exit__(self, *exc) -> None:
        sys.stdout = self.stdout
        if self.path is not None and exc[0] is None:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self.path.write_text("".join(self.parts))


def smoke_sized(cfg):
    """``cfg`` cut to the sizes of the tests' tiny config of its learner
    (``tests/configs/tiny*.yaml``: networks, buffer, batch, episodes, chunks, warm-up),
    its env, prior, grid and options kept: what a script's ``--smoke`` runs, seconds, to
    check the script's code, not its numbers."""
    import yaml

    from corerl_jax import config as config_lib

    name = "tiny.yaml" if cfg.algo == "ddpg" else f"tiny_{cfg.algo}.yaml"
    tiny = yaml.safe_load((ROOT / "tests" / "configs" / name).read_text())
    d = config_lib.to_dict(cfg)
    d[cfg.algo].update(tiny[cfg.algo])
    d["mixing"]["warmup_episodes"] = tiny["mixing"]["warmup_episodes"]
    d["sweep"].update({k: tiny["sweep"][k] for k in ("episodes", "chunk_episodes",
                                                     "eval_every")})
    return config_lib.validate(config_lib.from_dict(d))
