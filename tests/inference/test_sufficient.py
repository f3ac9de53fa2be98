"""Collapsed data (distinct rows with action counts) give the same likelihood and posterior."""

import arviz_stats
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpyro.infer.util import log_density

from bayes_modirl.errors import InputError
from bayes_modirl.inference import (
    ETA_PRIOR,
    counts_log_likelihood,
    log_likelihood,
    modirl_model,
    nuts,
    nuts_arguments,
    summarize,
)
from bayes_modirl.inference.nuts import run_nuts
from bayes_modirl.inference.sufficient import (
    COLLAPSE_MIN_STEPS,
    bucket_size,
    check_counts,
    collapse,
    expand_counts,
    one_hot_counts,
    pad_rows,
    rows_last,
)
from tests.inference.synthetic import NUTS_OPTIONS, softmax_actions, unit_q_features

QUICK = dict(NUTS_OPTIONS, log_likelihood=False, posterior_predictive=False)


def repeated_rows(seed: int, n_steps: int, n_rows: int, w=(0.5, 0.3, 0.2), eta=20.0):
    """Steps that revisit ``n_rows`` distinct feature rows, with softmax actions."""
    rng = np.random.default_rng(seed)
    base = unit_q_features(rng, n_rows)
    F = base[rng.integers(0, n_rows, size=n_steps)]
    return F, softmax_actions(rng, F, np.asarray(w), eta)


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 2**31 - 1),
    n_steps=st.integers(1, 60),
    n_rows=st.integers(1, 8),
    n_actions=st.integers(2, 5),
    dtype=st.sampled_from([np.float64, np.float32]),
)
def test_collapse_is_exact(seed, n_steps, n_rows, n_actions, dtype):
    rng = np.random.default_rng(seed)
    base = rng.normal(size=(n_rows, 2, n_actions)).astype(dtype)
    F = base[rng.integers(0, n_rows, size=n_steps)]
    actions = rng.integers(0, n_actions, size=n_steps)
    mask = rng.random(n_steps) < 0.8
    c = collapse(F, actions, mask)
    real = np.flatnonzero(mask)
    assert c.F.dtype == F.dtype
    np.testing.assert_array_equal(c.F[c.step_row[real]], F[real])
    assert np.all(c.step_row[~mask] == -1)
    # rows are distinct, numbered in order of first appearance, and the counts add up
    assert len({r.tobytes() for r in c.F}) == c.n_rows <= n_rows
    first_steps = np.unique(c.step_row[real], return_index=True)[1]
    np.testing.assert_array_equal(np.sort(first_steps), first_steps)
    expected = np.zeros((c.n_rows, n_actions), int)
    np.add.at(expected, (c.step_row[real], actions[real]), 1)
    np.testing.assert_array_equal(c.counts, expected)
    assert c.n_steps == mask.sum()


def test_collapse_falls_back_to_an_exact_grouping_when_hashes_collide(monkeypatch):
    from bayes_modirl.inference import sufficient

    F, actions = repeated_rows(0, 200, 7)
    monkeypatch.setattr(sufficient, "_hash_words", lambda words: np.zeros(len(words), np.uint64))
    c = sufficient.collapse(F, actions)
    assert c.n_rows == 7
    np.testing.assert_array_equal(c.F[c.step_row], F)


@pytest.mark.parametrize("factorised", [False, True])
@pytest.mark.parametrize("eta", [0.5, 30.0, 1e3])
def test_collapsed_log_likelihood_and_gradient_equal_the_steps(factorised, eta):
    F, actions = repeated_rows(1, 3000, 50)
    c = collapse(F, actions)
    w = np.array([0.2, 0.45, 0.35])

    def full(w, eta):
        return log_likelihood(F, actions, w, eta, factorised=factorised)

    F_t, counts_t = rows_last(c.F, c.counts)

    def rows(w, eta):
        return counts_log_likelihood(F_t, counts_t, w, eta, factorised=factorised)

    with jax.enable_x64(True):
        v_full, g_full = jax.value_and_grad(full, argnums=(0, 1))(jnp.asarray(w), jnp.asarray(eta))
        v_rows, g_rows = jax.value_and_grad(rows, argnums=(0, 1))(jnp.asarray(w), jnp.asarray(eta))
    np.testing.assert_allclose(float(v_rows), float(v_full), rtol=1e-12)
    for a, b in zip(g_rows, g_full, strict=True):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-10, atol=1e-9)


def test_padding_rows_with_zero_counts_changes_nothing():
    F, actions = repeated_rows(2, 500, 20)
    c = collapse(F, actions)
    padded = rows_last(*pad_rows(bucket_size(c.n_rows), c.F, c.counts))
    w = np.array([0.3, 0.3, 0.4])
    with jax.enable_x64(True):
        np.testing.assert_allclose(
            float(counts_log_likelihood(*padded, w, 9.0)),
            float(counts_log_likelihood(*rows_last(c.F, c.counts), w, 9.0)),
            rtol=1e-14,
        )


@pytest.mark.parametrize("eta", [None, 6.0])
def test_model_density_with_counts_equals_the_density_of_the_steps(eta):
    F, actions = repeated_rows(3, 400, 15)
    F_t, counts_t = rows_last(*collapse(F, actions)[:2])
    params = {"w": jnp.asarray([0.3, 0.5, 0.2])}
    if eta is None:
        params["eta"] = jnp.asarray(12.0)
    alpha = jnp.asarray([0.5, 1.0, 2.0])
    with jax.enable_x64(True):
        steps, _ = log_density(modirl_model, (F, actions, None, alpha, eta, ETA_PRIOR), {}, params)
        rows, _ = log_density(
            modirl_model, (F_t, None, None, alpha, eta, ETA_PRIOR, counts_t), {}, params
        )
    np.testing.assert_allclose(float(rows), float(steps), rtol=1e-12)


def test_steps_as_one_hot_rows_give_the_step_likelihood():
    F, actions = repeated_rows(11, 200, 200)
    mask = np.arange(200) % 4 != 0
    w = np.array([0.6, 0.1, 0.3])
    with jax.enable_x64(True):
        rows = counts_log_likelihood(*rows_last(F, one_hot_counts(actions, mask, 5)), w, 4.0)
        steps = log_likelihood(F, actions, w, 4.0, mask=mask)
    np.testing.assert_allclose(float(rows), float(steps), rtol=1e-12)


def test_expand_counts_gives_back_the_steps_up_to_order():
    F, actions = repeated_rows(4, 300, 12)
    c = collapse(F, actions)
    a, rows = expand_counts(c.counts)
    assert len(a) == 300
    key = lambda r, x: sorted(zip(r.tolist(), x.tolist(), strict=True))  # noqa: E731
    assert key(rows, a) == key(c.step_row, actions)


@settings(max_examples=200, deadline=None)
@given(n=st.integers(1, 10**8), minimum=st.sampled_from([1, 64]))
def test_bucket_sizes_bound_the_padding(n, minimum):
    b = bucket_size(n, minimum)
    assert b >= max(n, minimum)
    if n > max(minimum, 4):
        assert b <= 1.25 * n + 1
        assert bucket_size(b, minimum) == b  # a bucket is its own bucket
        # at most four bucket sizes per doubling
        below = range(b // 2 + 1, b + 1, max(1, b // 64))
        assert len({bucket_size(m, minimum) for m in below}) <= 5


@pytest.mark.parametrize(
    ("F_shape", "counts", "match"),
    [
        ((4, 3, 5), -np.ones((4, 5)), "non-negative whole"),
        ((4, 3, 5), np.full((4, 5), 0.5), "non-negative whole"),
        ((4, 3, 5), np.ones((4, 4)), "shape"),
        ((4, 3, 5), np.zeros((4, 5)), "all zero"),
        ((4, 5), np.ones((4, 5)), r"\(U, N, A\)"),
    ],
)
def test_bad_counts_raise_input_errors(F_shape, counts, match):
    with pytest.raises(InputError, match=match):
        check_counts(np.ones(F_shape), counts)


def test_actions_and_counts_together_raise():
    F, actions = repeated_rows(5, 50, 5)
    c = collapse(F, actions)
    with pytest.raises(InputError, match="not both"):
        run_nuts(c.F, actions[:5], **nuts_arguments(counts=c.counts, eta=10.0))
    with pytest.raises(InputError, match="actions are missing"):
        run_nuts(F, None, **nuts_arguments(eta=10.0))


def test_default_collapse_only_for_long_recordings_with_repeats():
    decide = nuts._collapsed_if_it_pays
    F, actions = repeated_rows(6, COLLAPSE_MIN_STEPS, 30)
    mask = np.ones(len(F), bool)
    assert decide(F[:-1], actions[:-1], mask[:-1], None) is None  # too short
    assert decide(F, actions, mask, None).n_rows == 30
    assert decide(F, actions, mask, False) is None
    assert decide(F[:100], actions[:100], mask[:100], True).n_rows <= 30
    distinct = unit_q_features(np.random.default_rng(0), COLLAPSE_MIN_STEPS)
    assert decide(distinct, actions, mask, None) is None  # nothing repeats: no gain


@pytest.fixture(scope="module")
def step_and_row_fits():
    """The same data and seed fitted step by step and collapsed (eta fixed)."""
    F, actions = repeated_rows(7, 800, 40)
    steps = run_nuts(F, actions, **nuts_arguments(eta=20.0, seed=3, collapse=False, **QUICK))
    rows = run_nuts(F, actions, **nuts_arguments(eta=20.0, seed=3, collapse=True, **QUICK))
    return F, actions, steps, rows


def test_collapsed_fit_has_the_same_posterior(step_and_row_fits):
    _, _, steps, rows = step_and_row_fits
    assert steps.attrs["collapsed"] == 0 and rows.attrs["collapsed"] == 1
    assert rows.attrs["n_rows"] == 40
    post = [d["posterior"]["w"] for d in (steps, rows)]
    mean = [p.mean(("chain", "draw")).values for p in post]
    sd = [p.std(("chain", "draw")).values for p in post]
    mcse = [arviz_stats.mcse(d, var_names=["w"])["w"].values for d in (steps, rows)]
    mcse_sd = [arviz_stats.mcse(d, var_names=["w"], method="sd")["w"].values for d in (steps, rows)]
    assert np.all(np.abs(mean[0] - mean[1]) < 4 * np.hypot(*mcse)), (mean, mcse)
    assert np.all(np.abs(sd[0] - sd[1]) < 4 * np.hypot(*mcse_sd)), (sd, mcse_sd)


def test_collapsed_fit_describes_the_steps(step_and_row_fits):
    F, actions, _, rows = step_and_row_fits
    cd = rows["constant_data"].dataset
    np.testing.assert_array_equal(cd["F"].values[cd["step_row"].values], F)
    np.testing.assert_array_equal(rows["observed_data"]["action"].values, actions)
    assert summarize(rows)["n_steps"] == 800


def test_counts_given_directly_match_the_automatic_collapse(step_and_row_fits):
    F, actions, _, rows = step_and_row_fits
    c = collapse(F, actions)
    direct = run_nuts(c.F, None, **nuts_arguments(counts=c.counts, eta=20.0, seed=3, **QUICK))
    np.testing.assert_array_equal(direct["posterior"]["w"].values, rows["posterior"]["w"].values)
    assert summarize(direct)["n_steps"] == 800


def test_data_sets_in_one_bucket_share_a_compilation(step_and_row_fits):
    size = nuts._sample._cache_size()
    F, actions = repeated_rows(8, 700, 55)  # 55 rows pad to the same 64 as 40
    run_nuts(F, actions, **nuts_arguments(eta=5.0, seed=1, alpha=0.5, collapse=True, **QUICK))
    F, actions = repeated_rows(9, 870, 200)  # 870 steps pad to the same 896 as 800
    run_nuts(F, actions, **nuts_arguments(eta=5.0, seed=1, collapse=False, **QUICK))
    assert nuts._sample._cache_size() == size


def test_pointwise_groups_of_a_collapsed_fit_are_per_step(step_and_row_fits):
    F, actions = repeated_rows(10, 300, 10)  # 10 rows: the compiled sampler of the fixture
    dt = run_nuts(F, actions, **nuts_arguments(eta=20.0, collapse=True, seed=0, **NUTS_OPTIONS))
    ll = dt["log_likelihood"]["action"].values
    assert ll.shape == (4, 1000, 300)
    w = dt["posterior"]["w"].values[1, 7]
    expected = np.asarray(log_likelihood(F, actions, w, 20.0))
    np.testing.assert_allclose(ll[1, 7].sum(), expected, rtol=1e-4)
    assert dt["posterior_predictive"]["action"].shape == (4, 1000, 300)


def test_float64_sampling_gives_the_same_posterior(step_and_row_fits):
    F, actions, _, rows = step_and_row_fits
    wide = run_nuts(
        F, actions, **nuts_arguments(eta=20.0, seed=3, collapse=True, x64=True, **QUICK)
    )
    assert wide.attrs["float64"] == 1 and rows.attrs["float64"] == 0
    assert wide["posterior"]["w"].dtype == np.float64
    means = [d["posterior"]["w"].mean(("chain", "draw")).values for d in (rows, wide)]
    mcse = [arviz_stats.mcse(d, var_names=["w"])["w"].values for d in (rows, wide)]
    assert np.all(np.abs(means[0] - means[1]) < 4 * np.hypot(*mcse)), (means, mcse)


def test_long_recordings_sample_in_float64_by_default():
    from bayes_modirl.inference.nuts import X64_MIN_STEPS

    F, actions = repeated_rows(12, X64_MIN_STEPS, 20)
    dt = run_nuts(F, actions, **nuts_arguments(eta=20.0, seed=0, **QUICK))
    assert dt.attrs["float64"] == 1 and dt.attrs["collapsed"] == 1 and dt.attrs["n_rows"] == 20
    assert summarize(dt)["n_steps"] == X64_MIN_STEPS
