"""How the sweep's programs are lowered for XLA:CPU where jax's default costs compile time.

jax lowers its random-bit hash (Threefry-2x32, behind every ``jax.random`` call) on the
CPU as a rolled loop: five iterations of four rounds, the rotation amounts loop-carried.
XLA:CPU turns each iteration's rounds into loop kernels whose LLVM compile time grows
with the array shape (up to a second for one ``u32[42, 10, 1]`` kernel of the TRPO
study): the random calls were about half the LLVM time of the TRPO chunk program and
most of every learner's init program. The unrolled form, which jax uses on every other
platform, has constant rotation amounts and compiles far faster. Both compute the same
32-bit integer hash, so every random bit, and every result, is the same.
"""

from __future__ import annotations

import contextlib


@contextlib.contextmanager
def unrolled_threefry():
    """Within the block, programs lowered for the CPU use jax's unrolled Threefry hash.

    The rule in force before is put back on exit. A jax without the (private) names
    used here lowers as it always does.
    """
    try:
        from jax._src import prng
        from jax._src.interpreters import mlir

        table = mlir._platform_specific_lowerings["cpu"]
        entry = mlir.LoweringRuleEntry(prng._threefry2x32_lowering_rule, True)
        prim = prng.threefry2x32_p
    except (ImportError, AttributeError, TypeError):
        yield
        return
    old = table.get(prim)
    table[prim] = entry
    try:
        yield
    finally:
        if old is None:
            table.pop(prim, None)
        else:
            table[prim] = old
