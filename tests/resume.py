"""A sweep stopped after its first chunk, then resumed: what the learners' tests compare
with the same sweep run whole."""

from __future__ import annotations

import pytest

from corerl_jax import sweep as sweep_lib
from corerl_jax.runtime import checkpoint


def resumed_after_first_chunk(cfg, out_dir):
    """Run ``cfg`` into ``out_dir``, stop it after one chunk (checkpoint step 1), resume it."""
    calls = []

    def stop_after_first_chunk():
        calls.append(1)
        return len(calls) == 1

    with pytest.raises(sweep_lib.SweepInterruptedError):
        sweep_lib.run(cfg, progress=False, log=lambda *_: None, out_dir=out_dir,
                      stop_requested=stop_after_first_chunk)
    assert checkpoint.latest_step(out_dir) == 1
    return sweep_lib.run(cfg, progress=False, log=lambda *_: None, out_dir=out_dir,
                         resume=True)
