"""Build step: the wheel carries the configs of ``configs/`` as ``corerl_jax/config_files``.

``configs/`` stays at the repository's root (a checkout and an editable install read it
there, :func:`corerl_jax.config.find_file`); building a wheel copies its YAML files into the package
so that an installed ``corerl-sweep NAME`` finds them. Everything else is in pyproject.toml.
"""

import shutil
from pathlib import Path

from setuptools import setup
from setuptools.command.build_py import build_py

CONFIGS = Path(__file__).resolve().parent / "configs"
PACKAGED = ("corerl_jax", "config_files")  # corerl_jax.config.PACKAGED_DIR


class BuildPyWithConfigs(build_py):
    """``build_py`` that also copies ``configs/*.yaml`` into the built package."""

    def run(self):
        super().run()
        if getattr(self, "editable_mode", False):  # an editable install reads configs/
            return
        files = sorted(CONFIGS.glob("*.yaml"))
        if not files:
            raise SystemExit(f"setup.py: no config in {CONFIGS} (is configs/ in the sdist?)")
        dest = Path(self.build_lib, *PACKAGED)
        dest.mkdir(parents=True, exist_ok=True)
        for f in files:
            shutil.copy2(f, dest / f.name)


setup(cmdclass={"build_py": BuildPyWithConfigs})
