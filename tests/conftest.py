"""Test-wide settings: CPU only, one cache folder for the run, shared fixtures."""

import os
import shutil
import tempfile

os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("MPLBACKEND", "Agg")

import pytest

#: Set by the first pytest process of a run (the controller with pytest-xdist): the cache
#: folder of the whole run, which worker processes, subprocesses and notebook kernels
#: inherit through the environment.
RUN_CACHE = "BAYES_MODIRL_TEST_CACHE"


def pytest_configure(config):
    """One cache folder for the run, never the user's: the Q-tables and JAX's persistent
    compilation cache. Every process of the run (the xdist workers, the CLI subprocesses,
    the notebooks' kernels) reads and writes the same compiled programs, so a program that
    one test compiled loads from disk in the next, also after
    :func:`_release_compiled_programs` dropped it from memory."""
    if RUN_CACHE in os.environ:  # a worker, or a pytest run inside a test
        return
    folder = tempfile.mkdtemp(prefix="bayes-modirl-tests-")
    config._bayes_modirl_cache = folder
    os.environ[RUN_CACHE] = folder
    os.environ["BAYES_MODIRL_CACHE"] = folder
    os.environ["JAX_COMPILATION_CACHE_DIR"] = os.path.join(folder, "jax")
    os.environ["JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS"] = "0"
    # the modules of the package's warning classes, imported here once: pytest-xdist
    # imports a warning's module in this process when a worker reports one, and two
    # workers' first reports at once have deadlocked on that import
    import bayes_modirl.inference  # noqa: F401


def pytest_unconfigure(config):
    folder = getattr(config, "_bayes_modirl_cache", None)
    if folder is not None:
        shutil.rmtree(folder, ignore_errors=True)
        for name in (RUN_CACHE, "BAYES_MODIRL_CACHE", "JAX_COMPILATION_CACHE_DIR"):
            os.environ.pop(name, None)


#: Memory mappings a test process may hold before :func:`_release_compiled_programs` drops
#: JAX's compiled programs (the kernel's limit, ``vm.max_map_count``, is 65530 by default).
MAX_MAPPINGS = 20_000


def _mappings() -> int | None:
    """How many memory mappings this process holds (None where /proc is not there)."""
    try:
        with open("/proc/self/maps", "rb") as maps:
            return sum(1 for _ in maps)
    except OSError:
        return None


@pytest.fixture(scope="module", autouse=True)
def _release_compiled_programs():
    """Drop JAX's compiled programs after a test module once the process holds many memory
    mappings. Each compiled program holds a few, and one process of the whole suite
    compiles thousands: past the kernel's limit (``vm.max_map_count``, 65530 here) XLA
    fails with "Failed to materialize symbols" (LLVM: "Cannot allocate memory") although
    memory is free. Below :data:`MAX_MAPPINGS` the programs are kept, so that the next
    module's fits of the same shapes compile nothing (where /proc is not there, they are
    dropped after every module)."""
    yield
    held = _mappings()
    if held is not None and held < MAX_MAPPINGS:
        return
    import gc

    import jax

    jax.clear_caches()
    gc.collect()


@pytest.fixture(scope="session")
def qtables():
    """Unit Q-tables of the default world (computed once per test session)."""
    from bayes_modirl.world.qtables import load_qtables

    return load_qtables()
