"""Unit Q-tables: shapes, the feature tensor, the cache and its invalidation."""

import numpy as np
import pytest

from bayes_modirl.world import qtables as qt
from bayes_modirl.world.config import WorldConfig


def test_shapes_and_unit_scale(qtables):
    assert qtables.values.shape == (3, 121, 5)
    assert qtables.modules == ("target", "obstacle", "walkway")
    # unit rewards: values lie in [0, 1 / (1 - γ)]
    assert qtables.values.min() >= 0
    assert qtables.values.max() <= 1 / (1 - 0.9) + 1e-9


def test_features_match_a_loop(qtables):
    rng = np.random.default_rng(0)
    s = rng.integers(0, 121, size=(40, 3))
    F = qtables.features(s)
    for t in range(40):
        for n in range(3):
            assert np.array_equal(F[t, n], qtables.values[n, s[t, n]])
    with pytest.raises(ValueError):
        qtables.features(s[:, :2])


def test_cache_is_written_then_read(tmp_path, monkeypatch):
    cfg = WorldConfig(mc_samples=50)
    first = qt.load_qtables(cfg, cache_dir=tmp_path)
    assert (tmp_path / f"qtables-{cfg.key()}.npz").exists()

    def fail(*_a, **_k):
        raise AssertionError("recomputed although cached")

    monkeypatch.setattr(qt, "compute_qtables", fail)
    second = qt.load_qtables(cfg, cache_dir=tmp_path)
    assert np.array_equal(first.values, second.values)


def test_changed_configuration_never_reads_a_stale_cache(tmp_path):
    cfg = WorldConfig(mc_samples=50)
    a = qt.load_qtables(cfg, cache_dir=tmp_path)
    changed = cfg.with_gamma((0.8, 0.9, 0.9))
    assert changed.key() != cfg.key()
    b = qt.load_qtables(changed, cache_dir=tmp_path)
    assert not np.allclose(a.values[0], b.values[0])
    assert np.allclose(b.values, qt.compute_qtables(changed).values)


def test_cache_file_with_another_configuration_is_ignored(tmp_path):
    cfg = WorldConfig(mc_samples=50)
    other = cfg.replace(step_length=0.2)
    qt.load_qtables(other, cache_dir=tmp_path)
    # plant the other configuration's tables under this configuration's name
    (tmp_path / f"qtables-{other.key()}.npz").rename(tmp_path / f"qtables-{cfg.key()}.npz")
    got = qt.load_qtables(cfg, cache_dir=tmp_path)
    assert np.allclose(got.values, qt.compute_qtables(cfg).values)


def test_configuration_round_trip_and_validation():
    cfg = WorldConfig().with_gamma([0.95, 0.9, 0.9])
    assert WorldConfig.from_dict(cfg.to_dict()) == cfg
    assert WorldConfig.from_dict(cfg.to_dict()).key() == cfg.key()
    from bayes_modirl.errors import InputError

    with pytest.raises(InputError, match="gamma"):
        WorldConfig().with_gamma((0.9, 1.2, 0.9))
    with pytest.raises(InputError, match="unknown"):
        WorldConfig.from_dict({"nonsense": 1})
