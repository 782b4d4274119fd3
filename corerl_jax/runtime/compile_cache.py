"""XLA's persistent compilation cache, on by default, so that a second run skips compiling.

XLA keys an entry by the program's HLO, the compile options, the jax/jaxlib versions and
the device, so a cached program cannot change a result. Only the sweep's entry points turn
it on, never an import, and a folder the user configured for jax is left alone. The traced
programs lie beside it in ``programs/`` (:mod:`corerl_jax.runtime.program_cache`).

Where: ``$CORERL_JAX_CACHE_DIR``, else ``$XDG_CACHE_HOME/corerl_jax/xla/<host>`` (default
``~/.cache/...``): XLA:CPU compiles for the host's instruction set and its key
does not name it, so machines with different CPUs sharing a home must not share programs.
Off: ``--no-compile-cache`` or ``CORERL_JAX_NO_COMPILE_CACHE=1``. A loaded program's log
line "+prefer-no-gather is not supported" is harmless: those features are tuning hints.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import platform
from pathlib import Path

import jax

ENV_DIR = "CORERL_JAX_CACHE_DIR"
ENV_OFF = "CORERL_JAX_NO_COMPILE_CACHE"
_TRUE = ("1", "true", "yes", "on")


def host_tag() -> str:
    """``<arch>-<hash>`` of this processor's model and instruction-set flags."""
    ident = platform.processor()
    try:
        with open("/proc/cpuinfo") as f:
            lines = [ln for ln in f if ln.startswith(("model name", "flags", "Features"))]
        ident = "".join(sorted(set(lines)))
    except OSError:
        pass
    return f"{platform.machine()}-{hashlib.sha1(ident.encode()).hexdigest()[:12]}"


def default_cache_dir() -> Path:
    """The cache folder: ``$CORERL_JAX_CACHE_DIR`` or the user's cache folder, per host."""
    if os.environ.get(ENV_DIR):
        return Path(os.environ[ENV_DIR]).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base).expanduser() / "corerl_jax" / "xla" / host_tag()


def disabled_by_env() -> bool:
    """Whether ``CORERL_JAX_NO_COMPILE_CACHE`` asks for no cache."""
    return os.environ.get(ENV_OFF, "").strip().lower() in _TRUE


def enable(path: str | Path | None = None) -> Path | None:
    """Turn the cache on (idempotent) and return its folder; None when the environment says
    off or the folder cannot be made (a read-only home must not stop a sweep). A folder in
    jax's config wins; under ``jax.distributed`` each process count has a sub-folder."""
    if disabled_by_env():
        return None
    current = jax.config.jax_compilation_cache_dir
    if current:
        return Path(current)
    folder = Path(path) if path is not None else default_cache_dir()
    if jax.process_count() > 1:
        # jax's key does not name the process count, and a program compiled for several
        # processes fails to run when loaded into one ("Function ... not found")
        folder = folder / f"processes-{jax.process_count()}"
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:
        return None
    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.0)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return folder


def programs_dir(folder: Path | None) -> Path | None:
    """Where :mod:`corerl_jax.runtime.program_cache` keeps traced programs: beside XLA's entries."""
    return None if folder is None else Path(folder) / "programs"


_SETTINGS = ("jax_compilation_cache_dir", "jax_persistent_cache_min_compile_time_secs",
             "jax_persistent_cache_min_entry_size_bytes")


@contextlib.contextmanager
def scoped(enabled: bool = True, path: str | Path | None = None):
    """:func:`enable` for the ``with`` block only, yielding the folder (None when off): jax's
    cache settings are restored after, so :func:`corerl_jax.run` leaves them as found."""
    from jax.experimental.compilation_cache import compilation_cache as jax_cache

    before = {name: getattr(jax.config, name) for name in _SETTINGS}
    folder = enable(path) if enabled else None
    changed = str(folder) != str(before["jax_compilation_cache_dir"]) and folder is not None
    if changed:
        jax_cache.reset_cache()  # jax decides once whether (and where) it caches
    try:
        yield folder
    finally:
        for name, value in before.items():
            jax.config.update(name, value)
        if changed:
            jax_cache.reset_cache()
