"""Every XLA:CPU workaround of the project, gated to the CPU and removable as a unit.

Each one exists only to make XLA:CPU compile the sweep's programs faster, and none
changes a bit of a result: on any other backend they are the plain computation (the
identity, ``jax.random.normal``, jax's own lowering). To remove them all, make
:func:`computed_once` return ``x``, :func:`normal_once` return ``jax.random.normal(key,
shape)`` and :func:`unrolled_threefry` a ``contextlib.nullcontext()``: the programs then
compute the same values, more slowly compiled on the CPU. ``CORERL_JAX_NO_CPU_WORKAROUNDS=1``
does that at trace time (the tests use it to check that claim).

The module lives in ``envs_jax`` because the envs call :func:`computed_once` and
``envs_jax`` imports nothing of ``corerl_jax``; ``corerl_jax`` imports it from here.
"""

from __future__ import annotations

import contextlib
import functools
import os
import threading
import warnings

import jax
import jax.numpy as jnp
import numpy as np

ENV_OFF = "CORERL_JAX_NO_CPU_WORKAROUNDS"


def enabled() -> bool:
    """Whether the workarounds apply (read when a program is traced or lowered)."""
    return os.environ.get(ENV_OFF, "").strip().lower() not in ("1", "true", "yes", "on")


def computed_once(x: jax.Array) -> jax.Array:
    """``x`` unchanged, but on the CPU computed once in the program.

    Why: XLA:CPU copies cheap element-wise work into every fusion that reads its result,
    and the random-bit hash behind ``jax.random`` is about 150 integer operations: the
    racecar's three random start values were recomputed in eight kernels of every DDPG
    chunk, 14 % of its instructions (compile time). ``lax.optimization_barrier`` does not
    stop that on the CPU; a product with the identity matrix is neither fused nor folded,
    so ``x`` is computed once and read from memory. Remove: return ``x``.

    On the CPU the product is exact for finite normal float32 values (the only ones the
    envs pass: random draws), but it is a sum over every element: a NaN or an infinity
    anywhere makes every element NaN, ``-0.0`` becomes ``+0.0`` and a subnormal flushes to
    zero. Every other backend gets ``x`` itself (no ``dot_general``: on a GPU it would run
    at TF32 and round the values).
    """
    x = jnp.asarray(x)
    if not enabled():
        return x
    return jax.lax.platform_dependent(x, cpu=_identity_product, default=lambda v: v)


def _identity_product(x: jax.Array) -> jax.Array:
    flat = jnp.ravel(x)
    n = flat.size
    # at least two columns: XLA rewrites a product over one element as a multiplication
    padded = jnp.pad(flat, (0, max(0, 2 - n)))
    eye = jnp.eye(padded.size, dtype=flat.dtype)
    out = jnp.matmul(padded[None, :], eye, precision=jax.lax.Precision.HIGHEST)
    return out[0, :n].reshape(jnp.shape(x))


def normal_once(key: jax.Array, shape: tuple[int, ...] = ()) -> jax.Array:
    """``jax.random.normal(key, shape)`` (float32), bit for bit; on the CPU its hash and
    its ``erf_inv`` computed once.

    Why: jax draws a normal as ``sqrt(2) erf_inv(u)`` with ``u`` uniform in (-1, 1), and
    XLA:CPU builds ``erf_inv`` from several kernels that each recompute ``u``'s hash, and
    copies ``erf_inv`` itself into every kernel that reads the normal: the PPO chunk's
    action noise was a third of its instructions. Remove: return
    ``jax.random.normal(key, shape)``.
    """
    plain = functools.partial(jax.random.normal, shape=shape, dtype=jnp.float32)
    if not enabled():
        return plain(key)
    return jax.lax.platform_dependent(key, cpu=functools.partial(_normal_cpu, shape=shape),
                                      default=plain)


def _normal_cpu(key: jax.Array, shape: tuple[int, ...]) -> jax.Array:
    lo = np.nextafter(np.float32(-1.0), np.float32(0.0), dtype=np.float32)
    u = _identity_product(jax.random.uniform(key, shape, jnp.float32, lo, np.float32(1.0)))
    return _identity_product(np.float32(np.sqrt(2)) * jax.lax.erf_inv(u))  # erf_inv once too


# --- the Threefry lowering ----------------------------------------------------------------
_LOCK = threading.Lock()
_ACTIVE = threading.local()  # .depth > 0: this thread is inside unrolled_threefry()
_INSTALLED: bool | None = None  # None: not tried yet; False: this jax has no such rule


def _jax_tables():
    """jax's (private) Threefry primitive and lowering tables: (primitive, CPU table,
    common table, entry type). Raises ImportError/AttributeError/KeyError on a jax
    without them."""
    from jax._src import prng
    from jax._src.interpreters import mlir

    prim = prng.threefry2x32_p
    cpu = mlir._platform_specific_lowerings["cpu"]
    if prim not in cpu or prim not in mlir._lowerings:
        raise KeyError("no CPU-specific Threefry lowering rule")
    return prim, cpu, mlir._lowerings, mlir.LoweringRuleEntry


def _install() -> bool:
    """Once per process, under the lock: put a dispatcher in place of jax's CPU Threefry rule.

    The dispatcher lowers with jax's own CPU rule (rolled), except in a thread inside
    :func:`unrolled_threefry`, where it lowers with jax's common rule (unrolled, the one
    every other platform uses). Outside a block it is jax's rule, so swapping it in while
    another thread lowers changes nothing there; it keeps the inline flag of the CPU rule
    (jax ANDs it with the common rule's, so the hash is emitted as a function, as jax does).
    """
    global _INSTALLED
    with _LOCK:
        if _INSTALLED is None:
            try:
                prim, cpu, common, entry_type = _jax_tables()
                rolled, unrolled = cpu[prim], common[prim]
            except (ImportError, AttributeError, KeyError, TypeError) as e:
                warnings.warn(
                    f"envs_jax.xla_cpu.unrolled_threefry cannot install itself on jax"
                    f" {jax.__version__} ({e}): CPU programs are lowered as jax does (the"
                    " same results, a slower compile)", RuntimeWarning, stacklevel=3)
                _INSTALLED = False
            else:
                def rule(ctx, *args, **params):
                    use = unrolled if getattr(_ACTIVE, "depth", 0) > 0 else rolled
                    return use.rule(ctx, *args, **params)

                cpu[prim] = entry_type(rule, rolled.inline)
                _INSTALLED = True
    return _INSTALLED


@contextlib.contextmanager
def unrolled_threefry():
    """Within the block, programs this thread lowers for the CPU use jax's unrolled Threefry.

    Why: jax lowers its random-bit hash (Threefry-2x32, behind every ``jax.random`` call)
    on the CPU as a rolled loop, five iterations of four rounds with the rotation amounts
    loop-carried, and XLA:CPU's compile time of those loop kernels grows with the shape
    (up to a second for one ``u32[42, 10, 1]`` kernel of the TRPO study; about half the
    LLVM time of the TRPO chunk). The unrolled form, which jax uses on every other
    platform, computes the same 32-bit hash and compiles far faster. Remove: use
    ``contextlib.nullcontext()``.

    Thread-safe: only this thread's lowerings change (others keep jax's rule). A jax
    without the private names used here warns once and lowers as it always does.
    """
    if not enabled() or not _install():
        yield
        return
    _ACTIVE.depth = getattr(_ACTIVE, "depth", 0) + 1
    try:
        yield
    finally:
        _ACTIVE.depth -= 1
