"""CORE-RL experiments in JAX: ``corerl_jax.run(config, **overrides) -> Results``.

    import corerl_jax
    res = corerl_jax.run("cartpole_ddpg_cpu", seeds=2, lams=[0, 4], episodes=30)
    res.results, res.summary  # pandas DataFrames of results.csv and summary.csv

``corerl_jax.load(out_dir)`` reads a finished or running sweep; ``config`` may name a
packaged config (``corerl-sweep --list-configs``). Importing the package imports no jax.
The modules a user opens first lie at the top; the packages hold the rest (docs/sweep.md).
A moved module's old path (``DEPRECATED_PATHS``) imports, for one release, with a
DeprecationWarning, as the very module object of the new path.
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
import typing
import warnings

from corerl_jax.runtime.version import __version__  # --version, meta.json, the program key

if typing.TYPE_CHECKING:  # for type checkers and the API reference; loaded lazily below
    from corerl_jax.api import Results, load, run


_API = ("run", "load", "Results")

__all__ = ["Results", "__version__", "load", "run"]  # _API and the version

# old module path -> its home now; removed in the release after next
DEPRECATED_PATHS = {
    **{f"{__name__}.{m}": f"{__name__}.outputs.{m}"
       for m in ("results", "stats", "plot", "plot_axes", "plot_style", "variance")},
    **{f"{__name__}.{m}": f"{__name__}.runtime.{m}"
       for m in ("program_cache", "fingerprint", "compile_cache", "checkpoint",
                 "hostdevices", "cpu_lowering")},
    **{f"{__name__}.{m}": f"{__name__}.learners.{m}"
       for m in ("networks", "replay", "noise", "episode_stats")},
}


def deprecation_message(old: str) -> str:
    """The warning an import of the moved module ``old`` gives."""
    return (f"{old} moved to {DEPRECATED_PATHS[old]}; import it from there (the old path"
            " goes in the next release)")


class _MovedModules:
    """The import hook of ``DEPRECATED_PATHS``: an old path is the new module itself."""

    @staticmethod
    def find_spec(fullname, path=None, target=None):
        """A spec loaded by this hook for an old path, else None (the others look)."""
        if fullname not in DEPRECATED_PATHS:
            return None
        return importlib.util.spec_from_loader(fullname, _MovedModules)

    @staticmethod
    def create_module(spec):
        """Warn at the importer's line, and answer the module at its new path."""
        # stacklevel 2: warnings skips the import machinery's frames
        warnings.warn(deprecation_message(spec.name), DeprecationWarning, stacklevel=2)
        module = importlib.import_module(DEPRECATED_PATHS[spec.name])
        spec.loader_state = module.__spec__
        return module

    @staticmethod
    def exec_module(module):
        """Nothing runs again: give the module back its own spec."""
        module.__spec__ = module.__spec__.loader_state  # the import set the alias's spec

    @staticmethod
    def get_code(fullname):
        """``python -m OLD``: warn, then run the new module."""
        return compile(f"import runpy, warnings\n"
                       f"warnings.warn({deprecation_message(fullname)!r}, DeprecationWarning)\n"
                       f"runpy.run_module({DEPRECATED_PATHS[fullname]!r}, run_name='__main__',"
                       f" alter_sys=True)\n", fullname, "exec")


if _MovedModules not in sys.meta_path:  # first: a stale file at an old path is not loaded
    sys.meta_path.insert(0, _MovedModules)


def __getattr__(name: str):
    if name in _API:
        value = getattr(importlib.import_module(f"{__name__}.api"), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
