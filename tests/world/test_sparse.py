"""Candidate action sequences between sparse samples, and their likelihood
(world/sparse.py, inference/latent.py); the fit itself is tested in
tests/workflow/test_fit_sparse.py."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from bayes_modirl.errors import InputError
from bayes_modirl.inference.latent import latent_arrays, latent_log_likelihood, padded
from bayes_modirl.workflow.simulate import simulate_study
from bayes_modirl.world.config import WorldConfig
from bayes_modirl.world.sparse import candidate_sequences, lattice_unit
from bayes_modirl.world.tracker import Tracker, record

CFG = WorldConfig()
QUIET = Tracker(rate_hz=3.3, sway_m=0.0, noise_m=0.0)


@pytest.fixture(scope="module")
def study(qtables):
    return simulate_study([0.5, 0.3, 0.2], 30.0, n_trials=2, n_steps=300, seed=2, qtables=qtables)


def test_lattice_unit_of_the_default_turns_and_a_bad_action_set():
    unit, k = lattice_unit(CFG)
    assert np.isclose(np.rad2deg(unit), 15.0)
    assert k.tolist() == [-2, -1, 0, 1, 2]
    with pytest.raises(InputError, match="multiples"):
        lattice_unit(WorldConfig(turns_deg=(-20.0, 0.0, 15.0)))


def test_the_walkers_own_actions_are_the_nearest_candidate(study):
    """Without sway or noise, the walker's decisions between two samples end exactly on
    the next sample, and the candidate that does is the walker's."""
    ep = study.episodes
    t, y = record(ep.xy[0], 0.1, QUIET, np.random.default_rng(0))
    c = candidate_sequences(t, y, study.layouts[0], CFG, 300, float(ep.heading[0, 0]))
    step_of = np.minimum((t / 0.1).astype(int), 299)
    found = 0
    for j in range(c.n_intervals):
        rows = np.flatnonzero(c.interval == j)
        if not len(rows):
            continue
        n = step_of[j + 1] - step_of[j]
        true = ep.actions[0, step_of[j] + 1 : step_of[j] + 1 + n]
        best = rows[np.argmin(c.sq_dist[rows])]
        assert c.sq_dist[best] < 1e-12
        # sequences that end on the sample: the walker's is one of them
        exact = rows[c.sq_dist[rows] < 1e-12]
        assert any(np.array_equal(c.actions[r, :n], true) for r in exact)
        # and the states of its decisions are the walker's (objects are taken as collected
        # where the samples' straight path touches them, which can differ by a step)
        r = next(r for r in exact if np.array_equal(c.actions[r, :n], true))
        found += np.array_equal(c.states[r, :n], ep.states[0, step_of[j] + 1 : step_of[j] + 1 + n])
    assert found > 0.95 * c.n_intervals


@pytest.mark.parametrize(("sigma", "body_sd"), [(0.03, None), ((0.01, 0.03), None), (0.03, 0.02)])
def test_forward_algorithm_equals_the_sum_over_every_chain_of_sequences(
    study, qtables, sigma, body_sd
):
    """Independent reference: sum, over every chain of candidates that join up (the end
    heading of one interval is the start of the next), of the product of their policy and
    emission terms, started uniform over the window; the emission isotropic, or with its
    own spread along and across the path (the end's offset projected on the path's
    direction and normal at the next sample, computed here with angles); with the body's
    position uncertain, each sequence's policy term the mean over its states' draws."""
    ep = study.episodes
    t, y = record(ep.xy[1], 0.1, Tracker(rate_hz=3.3), np.random.default_rng(3))
    keep = 6
    sd = None if body_sd is None else np.full(5, body_sd)
    c = candidate_sequences(t[:5], y[:5], study.layouts[1], CFG, 13, 0.1, keep=keep, body_sd=sd)
    arr = latent_arrays([c], qtables.features)
    w, eta, b = np.array([0.6, 0.3, 0.1]), 20.0, np.array([0.2, 0.0, 0.5, -0.3, -0.4])
    got = float(latent_log_likelihood(arr, jnp.asarray(w), eta, jnp.asarray(b), sigma))
    s_along, s_across = np.broadcast_to(sigma, 2)
    direction = np.arctan2(-c.normal[:, 0], c.normal[:, 1])[c.interval + 1]  # normal's right
    rel = np.arctan2(c.end_offset[:, 1], c.end_offset[:, 0]) - direction
    along, across = np.sqrt(c.sq_dist) * np.cos(rel), np.sqrt(c.sq_dist) * np.sin(rel)
    emission = (
        -(along**2) / (2 * s_along**2)
        - across**2 / (2 * s_across**2)
        - np.log(2 * np.pi * s_along * s_across)
    )

    states = c.states if body_sd is not None else c.states[:, None]
    R, K, S, N = states.shape
    if body_sd is not None:
        assert K > 1 and any((states[:, k] != states[:, 0]).any() for k in range(K))
    F = qtables.features(states.reshape(-1, N)).reshape(R, K, S, N, -1)
    v = np.empty(len(c.sq_dist))
    for r in range(len(v)):
        per_draw = []
        for k in range(K):
            total = 0.0
            for i in np.flatnonzero(c.mask[r]):
                z = eta * F[r, k, i].T @ w + b
                total += z[c.actions[r, i]] - np.log(np.exp(z).sum())
            per_draw.append(total)
        v[r] = np.logaddexp.reduce(per_draw) - np.log(K) + emission[r]
    by_interval = [np.flatnonzero(c.interval == j) for j in range(c.n_intervals)]
    assert not c.restart[1:].any() and all(len(g) for g in by_interval)
    terms = []
    for chain in itertools.product(*by_interval):
        if all(c.end[a] == c.start[b_] for a, b_ in itertools.pairwise(chain)):
            terms.append(sum(v[r] for r in chain) - np.log(c.window))
    assert len(terms) > 10
    want = float(np.logaddexp.reduce(terms))
    assert got == pytest.approx(want, rel=1e-4, abs=1e-3)


@pytest.mark.parametrize(
    "sigma",
    [pytest.param(0.035, marks=pytest.mark.slow), (0.01, 0.03)],  # (0.01, 0.03): the same code
)
def test_padding_the_arrays_changes_no_likelihood(study, qtables, sigma):
    """The arrays padded to a bucketed shape (as the fit's profiles use them) give the same
    log likelihood as the arrays themselves, and the shapes differ."""
    ep = study.episodes
    t, y = record(ep.xy[1], 0.1, Tracker(rate_hz=3.3), np.random.default_rng(3))
    c = candidate_sequences(t, y, study.layouts[1], CFG, 300, 0.1, radius=0.1)
    arr = latent_arrays([c], qtables.features)
    pad = padded(arr)
    assert len(pad.actions) > len(arr.actions) and pad.n_intervals > arr.n_intervals
    w, b = jnp.asarray([0.6, 0.3, 0.1]), jnp.asarray([0.2, 0.0, 0.5, -0.3, -0.4])
    want = float(latent_log_likelihood(arr, w, 20.0, b, sigma))
    assert float(latent_log_likelihood(pad, w, 20.0, b, sigma)) == pytest.approx(want, abs=1e-3)
    # and the same gradient, finite (padded sequences once made it NaN)
    grad = jax.grad(lambda w, a: latent_log_likelihood(a, w, 20.0, b, sigma))
    want = np.asarray(grad(w, arr))
    assert np.all(np.isfinite(want))
    np.testing.assert_allclose(np.asarray(grad(w, pad)), want, rtol=1e-4, atol=1e-3)


@pytest.mark.parametrize("sigma", [0.035, 0.01])
def test_the_sum_over_sequences_converges_within_a_few_spreads(study, qtables, sigma):
    """A 3.3 Hz recording with sway: keeping every sequence that ends within 4σ of the
    next sample gives the likelihood of keeping those within 6σ to 0.05 nats, while the
    24 nearest per start heading alone fall short by more than a nat (by tens of nats
    at σ = 3.5 cm)."""
    ep = study.episodes
    t, y = record(ep.xy[0], 0.1, Tracker(rate_hz=3.3), np.random.default_rng(4))
    w = jnp.asarray([0.5, 0.3, 0.2])

    def ll(radius: float) -> float:
        c = candidate_sequences(
            t, y, study.layouts[0], CFG, 300, float(ep.heading[0, 0]), radius=radius
        )
        return float(
            latent_log_likelihood(latent_arrays([c], qtables.features), w, 30.0, None, sigma)
        )

    nearest, within4, within6 = ll(0.0), ll(4 * sigma), ll(6 * sigma)
    assert abs(within6 - within4) < 0.05
    assert within6 - nearest > (10.0 if sigma > 0.02 else 1.0)


def test_the_states_under_the_bodys_uncertainty(study):
    """With ``body_sd``, each sequence's states are observed at :data:`BODY_POINTS`
    positions of its start, whose displacements have mean 0 and covariance sd² I; with
    sd 0 every draw is the state without it, with sd 2 cm some differ."""
    from bayes_modirl.world.sparse import BODY_POINTS, _ring

    interval = np.arange(200) % 7
    sd = np.linspace(0.005, 0.03, 7)
    d = np.stack(_ring(sd, interval))  # (K, P, 2)
    assert d.shape == (BODY_POINTS, 200, 2)
    assert np.allclose(d.mean(axis=0), 0.0, atol=1e-12)
    cov = np.einsum("kpi,kpj->pij", d, d) / BODY_POINTS
    assert np.allclose(cov, sd[interval, None, None] ** 2 * np.eye(2))
    ep = study.episodes
    t, y = record(ep.xy[0], 0.1, Tracker(rate_hz=3.3), np.random.default_rng(0))
    args = (t, y, study.layouts[0], CFG, 300, float(ep.heading[0, 0]))
    plain = candidate_sequences(*args, keep=4)
    zero = candidate_sequences(*args, keep=4, body_sd=np.zeros(len(t)))
    assert zero.states.shape == (len(plain.states), BODY_POINTS, *plain.states.shape[1:])
    assert all(np.array_equal(zero.states[:, k], plain.states) for k in range(BODY_POINTS))
    moved = candidate_sequences(*args, keep=4, body_sd=np.full(len(t), 0.02))
    changed = (moved.states != plain.states[:, None]).any(axis=-1)  # (R, K, S)
    share = changed[np.broadcast_to(plain.mask[:, None], changed.shape)].mean()
    assert 0.01 < share < 0.5
