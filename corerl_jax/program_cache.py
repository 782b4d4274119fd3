"""Compiled programs kept on disk, so that a second run skips tracing and compiling.

XLA's persistent cache (:mod:`corerl_jax.compile_cache`) skips the backend compile, but a
warm start would still trace the learner in Python and lower it to StableHLO, which is
most of what is left (1-3 s of a 2-6 s warm start on 2 cores). Here the sweep's chunk
program, the one that takes seconds to trace and compile, is kept as a serialized XLA
executable (``jax.experimental.serialize_executable``), under a key of everything that
went into it. A miss compiles exactly as without the cache (``fn.lower(*args).compile()``)
and stores the result; a hit loads that executable, so the second run runs the same
machine code as the first and its results are identical. The sweep's init program is
compiled as usual (a second or two), because a loaded init program of the
on-policy learners crashed XLA:CPU (jax 0.9.2); tests/test_compile_cache.py runs every
learner warm to catch such a crash.

A loaded program must be the one compiling would produce, so the key holds everything
that tracing and compiling read: the source of ``corerl_jax`` and ``envs_jax``; the
versions of jax, jaxlib and of every library traced through (flax, optax, brax, MuJoCo,
...); jax's configuration and ``XLA_FLAGS``; the processor (model and instruction-set
flags); the whole experiment config; the structure, shapes, dtypes and shardings of the
inputs; the devices; and a fingerprint of the learner object, with every array it holds
(the car-following env's recorded episodes, the racecar's track, probe states) hashed by
content. Code from outside these packages (an env or prior given by import path, or
registered from the user's module) is not in the key, so such programs are never cached:
they are compiled as usual. Any object the fingerprint cannot read disables the cache for
that program rather than risk a stale hit. Several processes (``--distributed``) compile
as usual too.
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import hashlib
import importlib
import importlib.metadata
import inspect
import json
import os
import pickle
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

import jax
import numpy as np

from corerl_jax import compile_cache

FORMAT = 2  # bump when the layout of a cache file changes (2: compiled executables)
PACKAGES = ("corerl_jax", "envs_jax")
TRACED_LIBRARIES = ("jax", "jaxlib", "flax", "optax", "chex", "numpy", "brax", "mujoco",
                    "mujoco-mjx", "playground")
_SOURCE_DIGEST: str | None = None


class UncacheableError(Exception):
    """The program's inputs hold something the key cannot describe: trace it as usual."""


def source_digest() -> str:
    """sha256 of every ``.py`` file of this project's packages (computed once)."""
    global _SOURCE_DIGEST
    if _SOURCE_DIGEST is None:
        h = hashlib.sha256()
        for pkg in PACKAGES:
            root = Path(sys.modules[pkg].__file__).parent if pkg in sys.modules else None
            if root is None:
                root = Path(importlib.import_module(pkg).__file__).parent
            for path in sorted(root.rglob("*.py")):
                h.update(str(path.relative_to(root.parent)).encode())
                h.update(path.read_bytes())
        _SOURCE_DIGEST = h.hexdigest()
    return _SOURCE_DIGEST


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


def _ours(cls: type) -> bool:
    return cls.__module__.split(".")[0] in PACKAGES


def _covered(obj) -> bool:
    """Whether the code of ``obj`` (a class or function) is in the key: ours or versioned."""
    module = (getattr(obj, "__module__", None) or "").split(".")[0]
    return module in PACKAGES or module.replace("_", "-") in TRACED_LIBRARIES or module in (
        "builtins", "jaxlib", "numpy", "math", "functools", "operator")


def fingerprint(obj, h=None, _seen: set | None = None, _depth: int = 0):
    """Hash an object graph by content: arrays by their bytes, plain values by repr.

    Walks dicts, sequences, dataclasses, pytrees and this project's own objects (their
    ``__dict__``); classes and functions count by name where their code is in the key.
    Raises :class:`UncacheableError` on anything else (code from outside this project, or an
    object of another library that is not a pytree): no key is better than a wrong one.
    """
    h = hashlib.sha256() if h is None else h
    seen = set() if _seen is None else _seen
    if _depth > 50:
        raise UncacheableError("the learner's object graph is too deep to fingerprint")
    upd = h.update
    if obj is None or isinstance(obj, bool | int | float | complex | str | bytes | np.dtype):
        upd(f"{type(obj).__name__}:{obj!r};".encode())
        return h
    if isinstance(obj, np.ndarray | np.generic | jax.Array):
        a = np.asarray(obj)
        upd(f"array:{a.dtype}:{a.shape};".encode())
        upd(np.ascontiguousarray(a).tobytes())
        return h
    if id(obj) in seen:
        upd(b"<seen>;")
        return h
    seen.add(id(obj))

    def rec(x):
        fingerprint(x, h, seen, _depth + 1)

    cls = type(obj)
    upd(f"{cls.__module__}.{cls.__qualname__}:".encode())
    if isinstance(obj, dict):
        upd(f"{len(obj)};".encode())
        for k, v in obj.items():
            rec(k)
            rec(v)
    elif isinstance(obj, list | tuple | set | frozenset):
        items = sorted(obj, key=repr) if isinstance(obj, set | frozenset) else obj
        upd(f"{len(items)};".encode())
        for v in items:
            rec(v)
    elif isinstance(obj, functools.partial):
        rec((obj.func, obj.args, obj.keywords))
    elif hasattr(obj, "__wrapped__") and callable(obj):  # jax.jit, functools.wraps
        rec(obj.__wrapped__)
    elif isinstance(obj, type) or inspect.isroutine(obj):
        if not _covered(obj):
            raise UncacheableError(f"{getattr(obj, '__qualname__', obj)!r} is code from outside"
                              f" {'/'.join(PACKAGES)}")
        upd(f"code:{obj.__module__}.{getattr(obj, '__qualname__', repr(obj))};".encode())
        if inspect.ismethod(obj):
            rec(obj.__self__)
    elif not _covered(cls):
        raise UncacheableError(f"a {cls.__module__}.{cls.__qualname__} is code from outside"
                          f" {'/'.join(PACKAGES)}")
    elif dataclasses.is_dataclass(obj):  # flax modules and structs included
        for f in dataclasses.fields(obj):
            if f.name not in ("parent", "name") or not _is_module(obj):
                upd(f"{f.name}=".encode())
                rec(getattr(obj, f.name, None))
    elif _ours(cls):
        rec(vars(obj))
    else:
        leaves, treedef = jax.tree.flatten(obj)
        if not leaves or (len(leaves) == 1 and leaves[0] is obj):
            raise UncacheableError(f"cannot fingerprint a {cls.__module__}.{cls.__qualname__}")
        upd(str(treedef).encode())
        for leaf in leaves:
            rec(leaf)
    return h


def _is_module(obj) -> bool:
    """A flax ``nn.Module`` (its ``parent`` and ``name`` are bookkeeping, not content)."""
    try:
        import flax.linen as nn
    except ImportError:  # pragma: no cover
        return False
    return isinstance(obj, nn.Module)


def program_key(name: str, args, *, context) -> str:
    """The cache key of program ``name`` called on ``args``, built in the learner ``context``.

    Raises :class:`UncacheableError` where the context holds code from outside this project.
    """
    leaves, treedef = jax.tree.flatten(args)
    avals = [(tuple(x.shape), str(x.dtype), str(getattr(x, "sharding", None)))
             for x in leaves]
    h = hashlib.sha256()
    h.update(json.dumps({"format": FORMAT, "name": name, "source": source_digest(),
                         "libraries": library_versions(), "jax": jax_settings(),
                         "treedef": str(treedef), "avals": avals,
                         "devices": [str(d) for d in jax.devices()],
                         "platform": jax.default_backend(),
                         # the entry is machine code: for this processor, with these flags
                         "host": compile_cache.host_tag(),
                         "xla_flags": os.environ.get("XLA_FLAGS", "")},
                        sort_keys=True).encode())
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
    """``fn`` (jitted) compiled for ``args``, through the program cache in ``folder``.

    ``context`` is every object the tracing reads besides ``args`` (the learner, the
    config), fingerprinted into the key; ``devices`` are the program's devices in mesh
    order (a loaded executable is bound to them). Without ``folder``, with several
    processes, or with an :class:`UncacheableError` context, it is plain
    ``fn.lower(*args).compile()``; a miss compiles the same way and stores the result.
    """
    key = None
    if folder is not None and jax.process_count() == 1:
        try:
            key = program_key(name, args, context=context)
        except UncacheableError as e:
            log(f"program cache: the {name} program is compiled as usual, not cached ({e})")
    if key is None:
        return Program(fn.lower(*args).compile(), loaded=False)
    path = Path(folder) / f"{name}-{key[:48]}.bin"
    found = _load(path, devices)
    if found is not None:
        return Program(found, loaded=True, key=key)
    with _no_xla_cache_write():  # this cache keeps it; XLA's would store it a second time
        compiled = fn.lower(*args).compile()
    _store(path, compiled)
    return Program(compiled, loaded=False, key=key)


@contextlib.contextmanager
def _no_xla_cache_write():
    """In this thread, XLA's persistent cache stores no program (its minimum compile time
    is set out of reach; other threads, e.g. the init compile, are not affected). Writing
    the chunk's executable there cost about 0.5 s of a cold racecar start and the disk
    space of a second copy. Without jax's (private) thread-local setting, it does nothing."""
    try:
        from jax._src import config as jax_config

        state = jax_config.persistent_cache_min_compile_time_secs
        ctx = state(float("inf"))
    except (ImportError, AttributeError, TypeError):
        ctx = contextlib.nullcontext()
    with ctx:
        yield


def _load(path: Path, devices):
    """The executable stored at ``path``, loaded on ``devices``; None when absent or unreadable."""
    from jax.experimental import serialize_executable

    try:
        payload = pickle.loads(path.read_bytes())
        if payload.get("format") != FORMAT:
            return None
        return serialize_executable.deserialize_and_load(
            payload["executable"], payload["in_tree"], payload["out_tree"],
            execution_devices=list(devices))
    except FileNotFoundError:
        return None
    except Exception:  # a corrupt or foreign file: compile again, and overwrite it
        return None


def _store(path: Path, compiled) -> None:
    """Write atomically (a crash leaves no half file); an unwritable folder or an
    executable XLA cannot serialize is no error: the next run compiles again."""
    from jax.experimental import serialize_executable

    try:
        executable, in_tree, out_tree = serialize_executable.serialize(compiled)
        blob = pickle.dumps({"format": FORMAT, "executable": executable, "in_tree": in_tree,
                             "out_tree": out_tree})
    except Exception:
        return
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name, suffix=".tmp")
        with os.fdopen(fd, "wb") as f:
            f.write(blob)
        os.replace(tmp, path)
    except OSError:
        pass
