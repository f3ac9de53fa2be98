"""Test-wide settings: CPU only, an isolated cache folder, shared fixtures."""

import os

os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("MPLBACKEND", "Agg")

import pytest


@pytest.fixture(scope="session", autouse=True)
def _isolated_cache(tmp_path_factory):
    """Cache Q-tables and compiled programs in a temporary folder, never in the user's."""
    folder = tmp_path_factory.mktemp("cache")
    old = os.environ.get("BAYES_MODIRL_CACHE")
    os.environ["BAYES_MODIRL_CACHE"] = str(folder)
    yield folder
    if old is None:
        os.environ.pop("BAYES_MODIRL_CACHE", None)
    else:
        os.environ["BAYES_MODIRL_CACHE"] = old


@pytest.fixture(scope="module", autouse=True)
def _release_compiled_programs():
    """Drop JAX's compiled programs after every test module. Each one holds a few memory
    mappings, and one process of the whole suite compiles thousands: past the kernel's
    limit (``vm.max_map_count``, 65530 here) XLA fails with "Failed to materialize
    symbols" (LLVM: "Cannot allocate memory") although memory is free."""
    yield
    import gc

    import jax

    jax.clear_caches()
    gc.collect()


@pytest.fixture(scope="session")
def qtables():
    """Unit Q-tables of the default world (computed once per test session)."""
    from bayes_modirl.world.qtables import load_qtables

    return load_qtables()
