"""Test helpers around the session's compilation caches (see conftest.py)."""

import contextlib

import jax


@contextlib.contextmanager
def compiled_afresh():
    """Within it, XLA's persistent cache is off: a test that counts backend compiles sees
    its own, not a program another test or worker of the session stored first. (Run the
    sweep with ``compile_cache=False`` too, so that the program cache is off as well.)"""
    before = jax.config.jax_enable_compilation_cache
    jax.config.update("jax_enable_compilation_cache", False)
    try:
        yield
    finally:
        jax.config.update("jax_enable_compilation_cache", before)
