"""A prior from an installed package is keyed by the content of its files, not by its
version: a package edited and reinstalled at the same version compiles anew.

The package is built here in a folder that looks like site-packages (a ``.dist-info``
with a version) and that the fingerprint takes for one; a new process is simulated by
forgetting the modules and the fingerprint's per-process digests."""

import importlib
import sys
import uuid

import jax.numpy as jnp
import pytest

from corerl_jax.runtime import fingerprint, program_cache

PRIOR = """
import jax.numpy as jnp
from flax import struct

from {name}.helpers import GAIN


@struct.dataclass
class Prior:
    k: jnp.ndarray

    def __call__(self, obs):
        return GAIN * (self.k @ obs)


def make_prior(env, options):
    return Prior(k=jnp.full((1, 4), -0.5, jnp.float32))
"""


@pytest.fixture(autouse=True)
def _own_secret(tmp_path_factory, monkeypatch):
    monkeypatch.setenv("XDG_CONFIG_HOME", str(tmp_path_factory.mktemp("config")))


def _package(root, name: str, gain: str, version: str = "0.1"):
    """Package ``name`` (``prior.py`` using ``helpers.GAIN``) and its dist-info in ``root``."""
    pkg = root / name
    pkg.mkdir(parents=True, exist_ok=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "helpers.py").write_text(f"GAIN = {gain}\n")
    (pkg / "prior.py").write_text(PRIOR.format(name=name))
    info = root / f"{name}-{version}.dist-info"
    info.mkdir(exist_ok=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: {version}\n")


def _new_process(name: str):
    """``name.prior`` imported afresh, as a new process would, with no digest remembered."""
    for mod in [m for m in sys.modules if m == name or m.startswith(name + ".")]:
        del sys.modules[mod]
    fingerprint._INSTALLED.pop(name, None)
    fingerprint._library_version.cache_clear()
    importlib.invalidate_caches()
    return importlib.import_module(f"{name}.prior")


@pytest.fixture
def site(tmp_path, monkeypatch):
    """A site-packages folder of this test, on ``sys.path`` and taken for an installed one."""
    folder = (tmp_path / "site-packages").resolve()
    folder.mkdir()
    roots = fingerprint._library_roots()
    monkeypatch.setattr(fingerprint, "_library_roots", lambda: (*roots, str(folder)))
    monkeypatch.syspath_prepend(str(folder))
    monkeypatch.setattr(sys, "dont_write_bytecode", True)
    return folder


def _key(mod):
    prior = mod.make_prior(None, {})
    return program_cache.program_key("chunk", (prior, jnp.zeros(4)), context={})


def test_an_installed_prior_edited_at_the_same_version_gets_a_new_key(site):
    name = f"fpkg_{uuid.uuid4().hex[:8]}"
    _package(site, name, "2.0")
    mod = _new_process(name)
    where = fingerprint.origin(f"{name}.prior")
    assert where.startswith(f"pkg:{name}==0.1:")  # installed: keyed by its files
    key = _key(mod)
    assert _key(_new_process(name)) == key  # unchanged: the same program
    _package(site, name, "3.25")  # a helper module edited, reinstalled at version 0.1
    with pytest.raises(program_cache.UncacheableError, match="changed on disk"):
        _key(mod)  # this process still runs the old code: no key rather than a wrong one
    edited = _key(_new_process(name))
    assert edited != key
    _package(site, name, "2.0")  # back to the first content: the first program again
    assert _key(_new_process(name)) == key


def test_an_editable_install_is_keyed_by_its_code_as_loaded(site, tmp_path, monkeypatch):
    """An editable install puts a dist-info in site-packages and leaves the source where it
    is: the fingerprint walks that code as it walks the user's own modules."""
    name = f"fpkg_{uuid.uuid4().hex[:8]}"
    source = tmp_path / "src"
    _package(source, name, "2.0")
    (site / f"{name}-0.1.dist-info").mkdir()
    (site / f"{name}-0.1.dist-info" / "METADATA").write_text(
        f"Metadata-Version: 2.1\nName: {name}\nVersion: 0.1\n")
    monkeypatch.syspath_prepend(str(source))
    key = _key(_new_process(name))
    assert fingerprint.origin(f"{name}.prior") == "user"
    assert _key(_new_process(name)) == key
    _package(source, name, "3.0")
    assert _key(_new_process(name)) != key
