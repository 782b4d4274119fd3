"""A content hash of an object graph, code included: what the program cache keys on.

Arrays count by their bytes, plain values by repr, containers, dataclasses, pytrees and
objects with a ``__dict__`` by their content. Code counts by where it comes from:

* ``corerl_jax``, ``envs_jax``, the standard library and the traced libraries
  (:data:`VERSIONED`): by name (their sources or versions are in the key);
* another installed package: by its ``.py`` files, so that one reinstalled at the same
  version gets a new key (files changed since loading make the key unreadable);
* the user's own code (``sys.path``, editable installs, ``__main__``, notebooks): as
  loaded, a module whole (bytecode, constants, plain globals, the user modules it refers
  to), so that an edited prior changes the hash and an edit not re-imported does not.

:func:`code_digests` gives one digest per module, for a checkpoint's record. What it cannot
read raises :class:`UncacheableError` (no key beats a wrong one). Not seen: code imported
by name at run time; globals it cannot hash (locks, loggers) count by their type.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import importlib.metadata
import inspect
import site
import sys
import sysconfig
import types
from pathlib import Path

import jax
import numpy as np

PACKAGES = ("corerl_jax", "envs_jax")
# top-level modules keyed by name==version: big, never edited in place, their versions in
# every program key (corerl_jax.runtime.program_cache.TRACED_LIBRARIES)
VERSIONED = frozenset({"jax", "jaxlib", "flax", "optax", "chex", "numpy", "brax", "mujoco",
                       "mujoco_playground"})
_PLAIN = (type(None), bool, int, float, complex, str, bytes, np.dtype, type(Ellipsis))
_MAX_DEPTH = 50


class UncacheableError(Exception):
    """The program's inputs hold something the key cannot describe: trace it as usual."""


def fingerprint(obj, h=None):
    """``h`` (a new sha256 when None) updated with the content of ``obj``; returns ``h``."""
    h = hashlib.sha256() if h is None else h
    _Walker(h).value(obj)
    return h


def fingerprint_types(treedef, h) -> None:
    """``h`` updated with every node type of a pytree structure (its code, as above) and
    every node's auxiliary data (a flax struct's static fields, a dict's keys)."""
    walker = _Walker(h)
    stack = [treedef]
    while stack:
        node = stack.pop()
        data = node.node_data()
        if data is not None:
            walker.code(data[0])
            walker.value(data[1])
        stack.extend(reversed(node.children()))


@functools.cache
def _library_roots() -> tuple[str, ...]:
    roots = {sysconfig.get_paths()[k] for k in ("purelib", "platlib")}
    roots.update(getattr(site, "getsitepackages", list)())
    return tuple(str(Path(r).resolve()) for r in roots)


_ORIGINS: dict[str, str] = {}  # the answers that cannot change in a process


def origin(module_name: str) -> str:
    """Where a module's code comes from: ``ours``, ``stdlib``, ``lib:<dist>==<version>``,
    ``pkg:<dist>==<version>:<digest of its files>`` or ``user`` (hashed as loaded)."""
    if module_name in _ORIGINS:
        return _ORIGINS[module_name]
    where, fixed = _origin(module_name)
    if fixed:
        _ORIGINS[module_name] = where
    return where


def _origin(module_name: str) -> tuple[str, bool]:
    """The origin, and whether it holds for the rest of the process."""
    top = module_name.split(".")[0]
    if top in PACKAGES:
        return "ours", True
    if top in sys.stdlib_module_names or top in sys.builtin_module_names:
        return "stdlib", True
    module = sys.modules.get(module_name) or sys.modules.get(top)
    file = getattr(module, "__file__", None)
    if file and str(Path(file).resolve()).startswith(_library_roots()):
        version = _library_version(top)
        if top in VERSIONED and version:
            return "lib:" + version, True
        return f"pkg:{version or top}:{installed_digest(top, file)}", False
    return "user", False


@functools.cache
def _library_version(top: str) -> str | None:
    """``<distribution>==<version>`` of an installed top-level module, when it is named as
    it imports (most are); None otherwise."""
    for name in (top, top.replace("_", "-")):
        try:
            return f"{name}=={importlib.metadata.version(name)}"
        except importlib.metadata.PackageNotFoundError:
            pass
    return None


def source_files(top: str, file: str) -> tuple[Path, list[Path]]:
    """``(base, files)``: every ``.py`` file of an installed top-level package (or its one
    file), relative to the folder ``base``."""
    module = sys.modules.get(top)
    folders = [Path(d) for d in getattr(module, "__path__", None) or ()]
    if not folders:
        one = Path(getattr(module, "__file__", None) or file)
        return one.parent, [one]
    return folders[0].parent, sorted(p for d in folders for p in d.rglob("*.py"))


def tree_digest(files: list[Path], base: Path) -> str:
    """sha256 of files' names (relative to ``base``) and bytes."""
    h = hashlib.sha256()
    for path in files:
        h.update(str(path.relative_to(base)).encode() + b"\0")
        h.update(path.read_bytes())
    return h.hexdigest()


_INSTALLED: dict[str, tuple[tuple, str]] = {}  # top -> (files' stat signature, digest)


def installed_digest(top: str, file: str) -> str:
    """The content digest of an installed package, read once per process;
    :class:`UncacheableError` once its files changed on disk (the old code may still run)."""
    base, files = source_files(top, file)
    try:
        signature = tuple((str(p), p.stat().st_mtime_ns, p.stat().st_size) for p in files)
        known = _INSTALLED.get(top)
        if known is None:
            known = _INSTALLED[top] = (signature, tree_digest(files, base))
    except (OSError, ValueError) as e:
        raise UncacheableError(f"the source of the installed package {top} cannot be read"
                               f" ({e})") from None
    if known[0] != signature:
        raise UncacheableError(f"the installed package {top} changed on disk since this"
                               " process first read it; restart to cache its programs again")
    return known[1]


def _by_content(where: str) -> bool:
    """Whether an object of a class from there counts by its attributes (not versioned)."""
    return where in ("ours", "user") or where.startswith("pkg:")


@functools.cache
def package_digest(pkg: str) -> str:
    """sha256 of every ``.py`` file of one of this project's packages (once per process)."""
    module = sys.modules.get(pkg) or importlib.import_module(pkg)
    root = Path(module.__file__).parent
    return tree_digest(sorted(root.rglob("*.py")), root.parent)


def code_digests(obj) -> dict[str, str]:
    """``{module: sha256}`` of the user modules (each alone, as loaded), installed packages
    (their files) and this project's packages that ``obj`` reaches: a resume must run the
    same code. :class:`UncacheableError` where the walk cannot read an object."""
    walker = _Walker(hashlib.sha256())
    walker.value(obj)
    out = {pkg: package_digest(pkg) for pkg in PACKAGES}
    for name in walker.code_owners:
        where = walker.origins.get(name, "")
        if where.startswith("pkg:"):
            out[name.split(".")[0]] = where.rpartition(":")[2]
    for name in walker.modules:
        alone = _Walker(hashlib.sha256(), only=name)
        alone.module(name)
        out[name] = alone.h.hexdigest()
    return dict(sorted(out.items()))


class _Walker:
    """One hash, with the objects and user modules already visited (cycles, repeats)."""

    def __init__(self, h, only: str | None = None):
        self.h = h
        self.only = only  # hash this user module alone: the others by name
        self.code_owners: set[str] = set()  # the modules whose code was named
        self.seen: set[int] = set()
        self.defined_ids: set[int] = set()
        self.keep: list = []  # what ``seen`` names stays alive: no id is reused in the walk
        self.modules: set[str] = set()
        self.origins: dict[str, str] = {}  # per walk: an installed package is read once
        self.depth = 0

    def origin(self, module_name: str) -> str:
        """:func:`origin`, once per module and walk."""
        if module_name not in self.origins:
            self.origins[module_name] = origin(module_name)
        return self.origins[module_name]

    def put(self, text: str) -> None:
        """Hash a marker (a type name, a field name): keeps neighbouring values apart."""
        self.h.update(text.encode())

    def value(self, obj) -> None:
        """Any object, by content (see the module docstring)."""
        if isinstance(obj, _PLAIN):
            self.put(f"{type(obj).__name__}:{obj!r};")
            return
        if isinstance(obj, np.ndarray | np.generic | jax.Array):
            a = np.asarray(obj)
            self.put(f"array:{a.dtype}:{a.shape};")
            self.h.update(np.ascontiguousarray(a).tobytes())
            return
        if id(obj) in self.seen:
            self.put("<seen>;")
            return
        if self.depth > _MAX_DEPTH:
            raise UncacheableError("the object graph is too deep to fingerprint")
        self.seen.add(id(obj))
        self.keep.append(obj)
        self.depth += 1
        try:
            self._compound(obj)
        finally:
            self.depth -= 1

    def _compound(self, obj) -> None:
        cls = type(obj)
        if isinstance(obj, type) or inspect.isroutine(obj):
            self.code(obj)
            return
        if isinstance(obj, types.ModuleType):
            self.put(f"module:{obj.__name__};")
            self.module(obj.__name__)
            return
        self.code(cls)
        if isinstance(obj, dict):
            self.put(f"{len(obj)};")
            for k, v in obj.items():
                self.value(k)
                self.value(v)
        elif isinstance(obj, list | tuple | set | frozenset):
            items = sorted(obj, key=repr) if isinstance(obj, set | frozenset) else obj
            self.put(f"{len(items)};")
            for v in items:
                self.value(v)
        elif isinstance(obj, functools.partial):
            self.value((obj.func, obj.args, obj.keywords))
        elif hasattr(obj, "__wrapped__") and callable(obj):  # jax.jit, functools.wraps
            self.value(obj.__wrapped__)
        elif isinstance(obj, property | staticmethod | classmethod):
            self.value([getattr(obj, n, None) for n in ("fget", "fset", "fdel", "__func__")])
        elif dataclasses.is_dataclass(obj):  # flax modules and structs included
            for f in dataclasses.fields(obj):
                if f.name not in ("parent", "name") or not _is_flax_module(obj):
                    self.put(f"{f.name}=")
                    self.value(getattr(obj, f.name, None))
        elif hasattr(obj, "__dict__") and _by_content(self.origin(cls.__module__)):
            self.value(vars(obj))
        else:
            leaves, treedef = jax.tree.flatten(obj)
            if not leaves or (len(leaves) == 1 and leaves[0] is obj):
                raise UncacheableError(f"cannot fingerprint a {cls.__module__}.{cls.__qualname__}")
            fingerprint_types(treedef, self.h)
            for leaf in leaves:
                self.value(leaf)

    def code(self, obj) -> None:
        """A class or function: by name where it is versioned, else by its code."""
        owner = getattr(obj, "__module__", None) or ""
        name = getattr(obj, "__qualname__", None) or getattr(obj, "__name__", repr(obj))
        self.put(f"code:{owner}.{name};")
        if inspect.ismethod(obj):
            self.value(obj.__self__)
            obj = obj.__func__
        self.code_owners.add(owner)
        where = self.origin(owner) if owner else "user"
        if self.only is not None and where == "user" and owner != self.only:
            self.put(f"in:{owner};")  # hashed on its own
            return
        if where != "user":
            self.put(f"{where};")
            if where == "ours" and isinstance(obj, types.FunctionType):
                self._closure(obj)  # our closures hold data too
            return
        if owner and owner not in sys.modules:
            raise UncacheableError(f"{owner}.{name}: its module is not imported")
        if owner:
            self.module(owner)
        self.defined(obj)

    def module(self, name: str) -> None:
        """A user module whole: everything it defines, its plain globals, its user imports."""
        if name in self.modules or self.origin(name) != "user":
            return
        if self.only is not None and name != self.only:
            return
        self.modules.add(name)
        module = sys.modules.get(name)
        if module is None:
            raise UncacheableError(f"module {name} is not imported")
        self.put(f"module:{name}{{")
        for attr, v in sorted(vars(module).items()):
            if attr.startswith("__"):
                continue
            self.put(f"{attr}=")
            if isinstance(v, types.ModuleType):
                self.put(f"module:{v.__name__};")
                self.module(v.__name__)
            elif isinstance(v, type) or inspect.isroutine(v):
                self.code(v)
            else:
                try:
                    self.value(v)
                except UncacheableError:
                    self.put(f"opaque:{type(v).__module__}.{type(v).__qualname__};")
        self.put("}")

    def defined(self, obj) -> None:
        """The code of a user function or class (methods, constants, bases)."""
        if id(obj) in self.defined_ids:
            self.put("<seen>;")
            return
        self.defined_ids.add(id(obj))
        self.keep.append(obj)
        if isinstance(obj, types.FunctionType):
            self.bytecode(obj.__code__)
            self._function_data(obj)
        elif isinstance(obj, type):
            for base in obj.__mro__[1:]:
                self.code(base)
            for attr, v in sorted(vars(obj).items()):
                if attr in ("__dict__", "__weakref__", "__doc__", "__module__", "__qualname__"):
                    continue
                self.put(f".{attr}=")
                try:
                    self.value(v)
                except UncacheableError:  # jax/dataclass bookkeeping (field tables, ...)
                    self.put(f"opaque:{type(v).__qualname__};")
        elif getattr(obj, "__wrapped__", None) is not None:  # a decorated function
            self.value(obj.__wrapped__)
        elif hasattr(obj, "__dict__"):  # a callable object
            self.value(vars(obj))
        else:
            raise UncacheableError(f"the code of {obj!r} cannot be read (not Python source)")

    def _function_data(self, fn: types.FunctionType) -> None:
        """What a function holds besides its code: defaults and closed-over values."""
        self.value((fn.__defaults__, fn.__kwdefaults__))
        self._closure(fn)

    def _closure(self, fn: types.FunctionType) -> None:
        for cell in fn.__closure__ or ():
            try:
                self.value(cell.cell_contents)
            except ValueError:  # an empty cell
                self.put("<empty>;")

    def bytecode(self, code: types.CodeType) -> None:
        """A code object: its instructions, names and constants (nested code included)."""
        self.put(f"bytecode:{code.co_argcount},{code.co_posonlyargcount},"
                 f"{code.co_kwonlyargcount},{code.co_flags};")
        self.h.update(code.co_code)
        self.value((code.co_names, code.co_varnames, code.co_freevars, code.co_cellvars))
        for c in code.co_consts:
            if isinstance(c, types.CodeType):
                self.bytecode(c)
            else:
                self.value(c)


def _is_flax_module(obj) -> bool:
    """A flax ``nn.Module`` (its ``parent`` and ``name`` are bookkeeping, not content)."""
    try:
        import flax.linen as nn
    except ImportError:  # pragma: no cover
        return False
    return isinstance(obj, nn.Module)
