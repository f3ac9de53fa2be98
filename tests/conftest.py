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


@pytest.fixture(scope="session")
def qtables():
    """Unit Q-tables of the default world (computed once per test session)."""
    from bayes_modirl.world.qtables import load_qtables

    return load_qtables()
