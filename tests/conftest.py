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


# XLA:CPU settings of the default selection (see pytest_configure)
FAST_COMPILE_FLAGS = ("--xla_backend_optimization_level=0", "--xla_cpu_use_fusion_emitters=false")


def pytest_configure(config):
    """The default selection's programs are tiny and run for well under a second, but
    each takes seconds to compile, and compiling is most of the suite's time. Two XLA:CPU
    settings halve it: LLVM's optimization level 0, and XLA's older LLVM-IR emitters for
    fused loops instead of its MLIR fusion emitters, whose pipeline costs about 10 ms per
    kernel at any level (a tiny DDPG chunk: 3.6-4.2 s of compile CPU at level 0 alone,
    1.3-2.3 s with both). The HLO passes are the same; values may differ in the last bits,
    and every comparison in these tests is between programs compiled alike. The programs
    also run slower (2-3x), so sessions that select long tests keep XLA's defaults. Set
    before jax starts its backend (workers inherit it); an emitter choice already in
    XLA_FLAGS is kept, and a level named there turns both settings off (e.g.
    ``XLA_FLAGS=--xla_backend_optimization_level=0`` measures level 0 alone). The CLI
    tests' subprocesses drop XLA_FLAGS: they compile with the defaults, as a user's run
    does."""
    flags = os.environ.get("XLA_FLAGS", "")
    if "--xla_backend_optimization_level" in flags or _selects_long_tests(
            config.option.markexpr or ""):
        return
    extra = [f for f in FAST_COMPILE_FLAGS if f.split("=")[0] not in flags]
    os.environ["XLA_FLAGS"] = " ".join([flags, *extra]).strip()
