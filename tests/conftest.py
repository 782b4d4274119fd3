import atexit
import os
import shutil
import tempfile

import jax

# Catch silent broadcasting bugs (rlax's convention).
jax.config.update("jax_numpy_rank_promotion", "raise")

# One persistent XLA cache for the whole test session, in-process and in the CLI
# subprocesses (they inherit the variable): tests that build the same tiny programs load
# them instead of compiling again. It is keyed by the program, so it cannot change a
# result, and it never touches the user's own cache folder.
if not os.environ.get("JAX_COMPILATION_CACHE_DIR"):
    _cache = tempfile.mkdtemp(prefix="corerl-jax-test-xla-cache-")
    atexit.register(shutil.rmtree, _cache, ignore_errors=True)
    os.environ["JAX_COMPILATION_CACHE_DIR"] = _cache
    os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"
    os.environ["JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES"] = "0"
    jax.config.update("jax_compilation_cache_dir", _cache)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)


# Markers of the tests that run long programs (learning runs, notebooks, the benchmarks'
# smoke run, whole CLI runs): sessions that select any of them keep XLA's default level.
_LONG = ("slow", "bench", "notebooks", "cli")


def _selects_long_tests(markexpr: str) -> bool:
    if not markexpr.strip():
        return True
    try:
        from _pytest.mark.expression import Expression

        expr = Expression.compile(markexpr)
        return any(expr.evaluate(lambda name, *_, m=m, **__: name == m) for m in _LONG)
    except Exception:  # another pytest: assume it does
        return True


def pytest_configure(config):
    """The default selection's programs are tiny and run for well under a second, but
    each takes seconds to compile: LLVM's optimization level 0 compiles XLA:CPU programs
    in about half the time (the HLO passes are the same; values may differ in the last
    bits, and every comparison in these tests is between programs compiled alike). It
    also runs them slower (2-3x), so sessions that select long tests keep the default
    level. Set before jax starts its backend (workers inherit it); a level named in
    XLA_FLAGS is kept. The CLI tests' subprocesses drop XLA_FLAGS: they compile at the
    default level, as a user's run does."""
    flags = os.environ.get("XLA_FLAGS", "")
    if "--xla_backend_optimization_level" in flags or _selects_long_tests(
            config.option.markexpr or ""):
        return
    os.environ["XLA_FLAGS"] = f"{flags} --xla_backend_optimization_level=0".strip()
