"""Compiled programs kept on disk, so that a second run skips tracing and compiling.

XLA's cache (:mod:`corerl_jax.runtime.compile_cache`) skips only the backend compile, and
tracing is most of a warm start. So the sweep's chunk program is kept as a serialized XLA
executable: a miss compiles as without the cache and stores it, a hit runs the same
machine code. The init program is compiled as usual: a loaded on-policy init program
crashed XLA:CPU (tests/test_compile_cache.py runs every learner warm).

The key holds all that tracing and compiling read: the project's source, the versions of
Python and the traced libraries, jax's configuration, ``XLA_FLAGS`` and
``CORERL_JAX_NO_CPU_WORKAROUNDS``, the processor, the inputs' structure, shapes, dtypes,
shardings and pytree types, the devices' models, and a fingerprint of the caller's
``context`` (:mod:`corerl_jax.runtime.fingerprint`, the user's own code as loaded). What
the fingerprint cannot read disables the cache for that program (one log line) rather
than risk a stale hit.

A hit unpickles the entry and runs its code, so only entries this installation wrote are
loaded: each carries an HMAC-SHA256 of key and content under a 32-byte secret in
``$XDG_CONFIG_HOME/corerl_jax/program-cache.key`` (mode 0600, outside the cache folder,
which may be shared). An untagged file is compiled again and overwritten, never unpickled;
a key file others can read or own turns the cache off (one log line).
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import hmac
import importlib.metadata
import json
import os
import pickle
import secrets
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

import jax

from corerl_jax.runtime import compile_cache
from corerl_jax.runtime import version as version_lib
from corerl_jax.runtime.fingerprint import (
    PACKAGES,
    UncacheableError,
    fingerprint,
    fingerprint_types,
    package_digest,
)
from envs_jax import xla_cpu

__all__ = ["UncacheableError", "compile_program", "fingerprint", "program_key"]

FORMAT = 3  # bump when the layout of a cache file changes (3: an HMAC before the pickle)
MAGIC = b"corerl-program-3\n"
TRACED_LIBRARIES = ("jax", "jaxlib", "flax", "optax", "chex", "numpy", "brax", "mujoco",
                    "mujoco-mjx", "playground")


def source_digest() -> str:
    """sha256 of every ``.py`` file of this project's packages (computed once)."""
    return hashlib.sha256("".join(package_digest(p) for p in PACKAGES).encode()).hexdigest()


def device_models() -> list[dict]:
    """Each device's platform, ``device_kind`` and compute capability (where the backend
    has one): what the machine code is for."""
    return [{"device": str(d), "platform": d.platform, "kind": d.device_kind,
             "compute_capability": str(getattr(d, "compute_capability", ""))}
            for d in jax.devices()]


def library_versions() -> dict[str, str]:
    """The installed version of each library a traced program may run through."""
    out = {"python": sys.version}
    for name in TRACED_LIBRARIES:
        try:
            out[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            out[name] = "absent"
    return out


def jax_settings() -> str:
    """jax's configuration values (x64, matmul precision, PRNG, ...), as a stable text."""
    return repr(sorted((k, repr(v)) for k, v in jax.config.values.items()))


def program_key(name: str, args, *, context) -> str:
    """The cache key of program ``name`` on ``args`` in the learner ``context``; raises
    :class:`UncacheableError` where the fingerprint cannot read them or no secret is usable."""
    leaves, treedef = jax.tree.flatten(args)
    secret_key()  # no readable secret: nothing can be loaded, so nothing is cached
    avals = [(tuple(x.shape), str(x.dtype), str(getattr(x, "sharding", None)))
             for x in leaves]
    h = hashlib.sha256()
    h.update(json.dumps({"format": FORMAT, "name": name, "source": source_digest(),
                         "version": version_lib.__version__,
                         "libraries": library_versions(), "jax": jax_settings(),
                         "treedef": str(treedef), "avals": avals,
                         "devices": device_models(),
                         # the CPU workarounds are decided when the program is traced
                         "cpu_workarounds": xla_cpu.enabled(),
                         "platform": jax.default_backend(),
                         # the entry is machine code: for this processor, with these flags
                         "host": compile_cache.host_tag(),
                         "xla_flags": os.environ.get("XLA_FLAGS", "")},
                        sort_keys=True).encode())
    fingerprint_types(treedef, h)  # the code of the inputs' pytree types (a user's prior)
    fingerprint(context, h)
    return h.hexdigest()


@dataclasses.dataclass
class Program:
    """A compiled program, called on pytrees; ``loaded``: tracing and compiling were skipped."""

    call: Callable
    loaded: bool
    key: str | None = None

    def __call__(self, *args):
        return self.call(*args)


def compile_program(fn: Callable, args: tuple, *, name: str, context, folder: Path | None,
                    devices, log: Callable = lambda *_: None) -> Program:
    """``fn`` (jitted) compiled for ``args`` through the cache in ``folder``; ``context``:
    what tracing reads besides ``args``; ``devices``: in mesh order (an executable is bound
    to them). Plain ``fn.lower(*args).compile()`` without ``folder``, with several
    processes or an unreadable context."""
    key = None
    if folder is not None and jax.process_count() == 1:
        try:
            key = program_key(name, args, context=context)
        except UncacheableError as e:
            log(f"program cache: the {name} program is compiled as usual, not cached ({e})")
    if key is None:
        return Program(fn.lower(*args).compile(), loaded=False)
    path = Path(folder) / f"{name}-{key[:48]}.bin"
    found = _load(path, key, devices)
    if found is not None:
        return Program(found, loaded=True, key=key)
    with _no_xla_cache_write():  # this cache keeps it; XLA's would store it a second time
        compiled = fn.lower(*args).compile()
    _store(path, key, compiled)
    return Program(compiled, loaded=False, key=key)


@contextlib.contextmanager
def _no_xla_cache_write():
    """In this thread (not the init compile's), XLA's cache stores no program: the chunk's
    executable is kept here, and a second copy costs time and disk. Without jax's
    (private) thread-local setting, it does nothing."""
    try:
        from jax._src import config as jax_config

        state = jax_config.persistent_cache_min_compile_time_secs
        ctx = state(float("inf"))
    except (ImportError, AttributeError, TypeError):
        ctx = contextlib.nullcontext()
    with ctx:
        yield


def key_file() -> Path:
    """Where the installation's secret key lives: the user's config folder, never the cache."""
    base = os.environ.get("XDG_CONFIG_HOME") or str(Path.home() / ".config")
    return Path(base).expanduser() / "corerl_jax" / "program-cache.key"


def secret_key() -> bytes:
    """The 32-byte secret that tags this installation's entries, created on first use;
    :class:`UncacheableError` when unreadable or readable by others (its tags would prove
    nothing)."""
    path = key_file()
    try:
        if not path.exists():
            path.parent.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=".key-")  # mode 0600
            with os.fdopen(fd, "wb") as f:
                f.write(secrets.token_bytes(32))
            try:
                os.link(tmp, path)  # atomic, and never replaces a key another process made
            except FileExistsError:
                pass
            except OSError:  # no hard links on this file system: the last writer's key wins
                os.replace(tmp, path)
            finally:
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(tmp)
        st = path.stat()
        if os.name == "posix" and (st.st_mode & 0o077 or st.st_uid != os.getuid()):
            raise UncacheableError(f"the key file {path} is readable by others or not this"
                                   " user's (expected mode 0600)")
        secret = path.read_bytes()
    except OSError as e:
        raise UncacheableError(f"no usable key file {path} ({e.strerror or e})") from None
    if len(secret) != 32:
        raise UncacheableError(f"the key file {path} does not hold a 32-byte key")
    return secret


def _tag(key: str, blob: bytes) -> bytes:
    return hmac.new(secret_key(), key.encode() + b"\0" + blob, hashlib.sha256).digest()


def _load(path: Path, key: str, devices):
    """The executable stored at ``path`` under ``key``, loaded on ``devices``; None when
    absent, unreadable, or not tagged by this installation (then it is not unpickled)."""
    from jax.experimental import serialize_executable

    try:
        data = path.read_bytes()
        head, tag, blob = data[:len(MAGIC)], data[len(MAGIC):len(MAGIC) + 32], data[
            len(MAGIC) + 32:]
        if head != MAGIC or not hmac.compare_digest(tag, _tag(key, blob)):
            return None
        payload = pickle.loads(blob)  # written by this installation (checked above)
        return serialize_executable.deserialize_and_load(
            payload["executable"], payload["in_tree"], payload["out_tree"],
            execution_devices=list(devices))
    except (FileNotFoundError, UncacheableError):
        return None
    except Exception:  # a corrupt file: compile again, and overwrite it
        return None


def _store(path: Path, key: str, compiled) -> None:
    """Write atomically; an unwritable folder or an unserializable executable is no error
    (the next run compiles again)."""
    from jax.experimental import serialize_executable

    try:
        executable, in_tree, out_tree = serialize_executable.serialize(compiled)
        blob = pickle.dumps({"format": FORMAT, "executable": executable, "in_tree": in_tree,
                             "out_tree": out_tree})
        data = MAGIC + _tag(key, blob) + blob
    except Exception:
        return
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
    except OSError:
        pass
