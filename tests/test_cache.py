"""The user cache: its folder, what writes into it, ``bayes-modirl cache info|clear``."""

import sys
from pathlib import Path

import jax
import pytest

import bayes_modirl
from bayes_modirl import cache
from bayes_modirl.workflow.cli import build_parser, main
from bayes_modirl.workflow.example import EXAMPLE_DIR
from bayes_modirl.world import qtables as qt
from bayes_modirl.world.config import WorldConfig

PACKAGE = Path(bayes_modirl.__file__).resolve().parent


def test_the_environment_variable_moves_the_whole_cache(tmp_path, monkeypatch):
    monkeypatch.setenv("BAYES_MODIRL_CACHE", str(tmp_path / "c"))
    assert cache.cache_dir() == tmp_path / "c"
    assert cache.qtables_cache_dir() == tmp_path / "c" / "qtables"
    assert cache.jax_cache_dir() == tmp_path / "c" / "jax"
    assert qt.default_cache_dir() == tmp_path / "c" / "qtables"


def test_relative_environment_variable_is_made_absolute(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv("BAYES_MODIRL_CACHE", "here")
    assert cache.cache_dir() == tmp_path.resolve() / "here"


def test_default_folder_is_the_user_cache_folder(tmp_path, monkeypatch):
    monkeypatch.delenv("BAYES_MODIRL_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    if sys.platform.startswith("linux"):
        assert cache.cache_dir() == tmp_path / "bayes_modirl"
    folder = cache.cache_dir()
    assert folder.is_absolute()
    assert PACKAGE not in folder.parents and Path.cwd() not in folder.parents
    assert qt.default_cache_dir() == folder / "qtables"


def test_qtables_are_cached_in_the_cache_folder(tmp_path, monkeypatch):
    monkeypatch.setenv("BAYES_MODIRL_CACHE", str(tmp_path))
    cfg = WorldConfig(mc_samples=50)
    qt.load_qtables(cfg)
    assert [p.name for p in (tmp_path / "qtables").iterdir()] == [f"qtables-{cfg.key()}.npz"]


def test_compilation_cache_defaults_to_the_cache_folder(tmp_path, monkeypatch):
    from bayes_modirl.inference import enable_compilation_cache

    monkeypatch.setenv("BAYES_MODIRL_CACHE", str(tmp_path))
    before = (
        jax.config.jax_compilation_cache_dir,
        jax.config.jax_persistent_cache_min_compile_time_secs,
    )
    try:
        assert enable_compilation_cache() == tmp_path / "jax"
        assert jax.config.jax_compilation_cache_dir == str(tmp_path / "jax")
        assert (tmp_path / "jax").is_dir()
    finally:
        jax.config.update("jax_compilation_cache_dir", before[0])
        jax.config.update("jax_persistent_cache_min_compile_time_secs", before[1])


def _fill(root: Path) -> None:
    (root / "qtables").mkdir(parents=True)
    (root / "qtables" / "qtables-abc.npz").write_bytes(b"x" * 2048)
    (root / "jax" / "sub").mkdir(parents=True)
    (root / "jax" / "sub" / "prog").write_bytes(b"y" * 10)


def test_info_reports_folder_contents_and_sizes(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("BAYES_MODIRL_CACHE", str(tmp_path))
    _fill(tmp_path)
    info = {e.name: e for e in cache.cache_info()}
    assert (info["qtables"].files, info["qtables"].bytes) == (1, 2048)
    assert (info["jax"].files, info["jax"].bytes) == (1, 10)
    assert main(["cache", "info"]) == 0
    out = capsys.readouterr().out
    assert str(tmp_path) in out
    assert "qtables/" in out and "2.0 KiB" in out
    assert "jax/" in out and "10 B" in out
    assert "total: 2 files" in out


def test_clear_empties_the_cache_and_keeps_foreign_files(tmp_path, monkeypatch, capsys):
    root = tmp_path / "c"
    monkeypatch.setenv("BAYES_MODIRL_CACHE", str(root))
    _fill(root)
    assert main(["cache", "clear"]) == 0
    assert "removed 2 files" in capsys.readouterr().out
    assert not root.exists()
    assert all(e.files == 0 for e in cache.cache_info())
    # a folder of the user's that also holds other files keeps them
    _fill(root)
    (root / "notes.txt").write_text("mine")
    cache.clear_cache()
    assert [p.name for p in root.iterdir()] == ["notes.txt"]
    # clearing an empty or missing cache is fine
    cache.clear_cache()
    monkeypatch.setenv("BAYES_MODIRL_CACHE", str(tmp_path / "never"))
    assert main(["cache", "clear"]) == 0
    assert "removed 0 files (0 B)" in capsys.readouterr().out


def test_cache_command_needs_an_action(capsys):
    assert main(["cache"]) == 2
    assert capsys.readouterr().err.count("\n") == 1
    assert main(["cache", "wipe"]) == 2


@pytest.mark.parametrize(
    ("n", "text"), [(0, "0 B"), (1023, "1023 B"), (1536, "1.5 KiB"), (5 * 2**20, "5.0 MiB")]
)
def test_format_size(n, text):
    assert cache.format_size(n) == text


def test_example_study_is_package_data():
    # inside the package (bayes_modirl/data links to the repository's data/ in a checkout)
    assert EXAMPLE_DIR == PACKAGE / "data" / "example"
    assert EXAMPLE_DIR.resolve() == (PACKAGE / "data").resolve() / "example"
    names = {p.name for p in EXAMPLE_DIR.iterdir()}
    assert names == {"README.md", "layout.csv", "subjects.csv", "trajectories.csv", "truth.json"}
    assert bayes_modirl.EXAMPLE_DIR == EXAMPLE_DIR


def test_example_command_writes_into_the_current_folder_by_default():
    assert build_parser().parse_args(["example"]).out == Path("example")


def test_compiled_programs_are_kept_until_there_are_too_many():
    """``release_compiled_programs`` keeps JAX's programs while fewer than its limit have
    been compiled since the last release (a second call of the same shapes compiles
    nothing), and drops them past it (the same shapes compile again)."""
    import jax.numpy as jnp

    from bayes_modirl.inference.compilation import release_compiled_programs

    release_compiled_programs(limit=-1)  # listening, and nothing kept

    @jax.jit
    def f(x):
        return jnp.sin(x) * 3.0

    x = jnp.ones(17)
    f(x)
    assert f._cache_size() == 1
    assert not release_compiled_programs(limit=10)
    f(x)
    assert f._cache_size() == 1
    assert release_compiled_programs(limit=0)
    assert f._cache_size() == 0
