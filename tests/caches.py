"""Test helpers around the session's compilation caches (see conftest.py)."""

import contextlib

import jax

# Set-up programs a sweep compiles once before its own (the learner's probe states); not
# counted, so that a count is the sweep's programs and anything compiled besides them.
SETUP_PROGRAMS = ("jit(draw_probe_points)",)


@contextlib.contextmanager
def counted_compiles():
    """A list with one entry (its seconds) per XLA backend compile in the block, set-up
    programs (:data:`SETUP_PROGRAMS`) aside, with XLA's persistent cache off meanwhile: a
    test that counts compiles sees its own, not a program another test or worker of the
    session stored first. (Run the sweep with ``compile_cache=False`` too, so that the
    program cache is off as well.)"""
    count = []

    def listener(event, duration, **kwargs):
        if (event == "/jax/core/compile/backend_compile_duration"
                and kwargs.get("fun_name") not in SETUP_PROGRAMS):
            count.append(duration)

    before = jax.config.jax_enable_compilation_cache
    jax.config.update("jax_enable_compilation_cache", False)
    jax.monitoring.register_event_duration_secs_listener(listener)
    try:
        yield count
    finally:
        jax.monitoring.unregister_event_duration_listener(listener)
        jax.config.update("jax_enable_compilation_cache", before)
