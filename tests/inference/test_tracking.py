"""The likelihood with the walker's body and gait hidden (inference/tracking.py), and the
Laplace approximation of the sparse fits (inference/latent.py)."""

import numpy as np
import pytest
from scipy.stats import multivariate_normal

from bayes_modirl.inference.candidates import Candidates
from bayes_modirl.inference.latent import (
    _negative_value_and_grad,
    device_arrays,
    fit_latent_map,
    laplace_draws,
    latent_arrays,
)
from bayes_modirl.inference.tracking import (
    DRIFT_M,
    SWAY_DRIFT_M,
    SWAY_PRIOR_M,
    filtered_body,
    tracking_arrays,
    tracking_log_likelihood,
)

A = 5  # actions


def _chain(y: np.ndarray, d: np.ndarray, normal: np.ndarray, times: np.ndarray) -> Candidates:
    """One candidate per interval (one heading): the walk's displacement ``d[j]`` between
    samples walked from ``y``, with every decision's state the same."""
    J = len(d)
    return Candidates(
        states=np.zeros((J, 1, 3), int),
        actions=np.zeros((J, 1), int),
        mask=np.ones((J, 1), bool),
        sq_dist=np.zeros(J),
        end_offset=y[:-1] + d - y[1:],
        interval=np.arange(J),
        start=np.zeros(J, int),
        end=np.zeros(J, int),
        restart=np.eye(1, J, dtype=bool)[0],
        skipped=np.zeros(J, bool),
        times=times,
        normal=normal,
        window=1,
        n_steps=J,
        offset=0.0,
    )


def _recorded_candidates(study, i: int, heading: float, n_steps: int) -> Candidates:
    """Trial ``i`` of ``study`` recorded at 3.3 Hz (seed ``i``), its candidate sequences
    walked with ``n_steps`` steps from the lattice at ``heading``."""
    from bayes_modirl.world.config import WorldConfig
    from bayes_modirl.world.sparse import candidate_sequences
    from bayes_modirl.world.tracker import Tracker, record

    t, xy = record(study.episodes.xy[i], 0.1, Tracker(rate_hz=3.3), np.random.default_rng(i))
    return candidate_sequences(t, xy, study.layouts[i], WorldConfig(), n_steps, heading)


def _dense(y, d, normal, times, sigma, f):
    """The linear-Gaussian model as one dense joint: body p_{j+1} = p_j + d_j + drift, an
    oscillator (g, h) turning by 2πfΔt, y_j = p_j + g_j n_j + noise; a vague prior on p_0
    (sd 100 m) and N(0, a²) on (g_0, h_0). Returns the states' mean and covariance (x_j =
    (p, g, h) stacked) and the samples' mean and covariance."""
    J = len(d)
    D = 4 * (J + 1)
    mean = np.zeros(D)
    # state j = (p, g, h): x_j = F_j x_{j-1} + (d, 0, 0) + w_j
    P0 = np.diag([100.0**2, 100.0**2, SWAY_PRIOR_M**2, SWAY_PRIOR_M**2])
    Q = np.diag([DRIFT_M**2, DRIFT_M**2, SWAY_DRIFT_M**2, SWAY_DRIFT_M**2])
    # x = M z + c with z the independent innovations (x_0's and the w_j's)
    M = np.zeros((D, D))
    M[:4, :4] = np.eye(4)
    blocks = [np.eye(4)]
    for j in range(1, J + 1):
        th = 2 * np.pi * f * (times[j] - times[j - 1])
        F = np.eye(4)
        F[2:, 2:] = [[np.cos(th), -np.sin(th)], [np.sin(th), np.cos(th)]]
        blocks = [F @ b for b in blocks] + [np.eye(4)]
        for i, b in enumerate(blocks):
            M[4 * j : 4 * j + 4, 4 * i : 4 * i + 4] = b
        mean[4 * j : 4 * j + 2] = mean[4 * (j - 1) : 4 * (j - 1) + 2] + d[j - 1]
        mean[4 * j + 2 : 4 * j + 4] = 0.0
    Z = np.zeros((D, D))
    Z[:4, :4] = P0
    for j in range(1, J + 1):
        Z[4 * j : 4 * j + 4, 4 * j : 4 * j + 4] = Q
    cov_x = M @ Z @ M.T
    H = np.zeros((2 * (J + 1), D))
    for j in range(J + 1):
        H[2 * j : 2 * j + 2, 4 * j : 4 * j + 2] = np.eye(2)
        H[2 * j : 2 * j + 2, 4 * j + 2] = normal[j]
    cov_y = H @ cov_x @ H.T + sigma**2 * np.eye(2 * (J + 1))
    return mean, cov_x, H @ mean, cov_y, H


def _reference(y, d, normal, times, sigma, f) -> float:
    """log p(y_1..y_J | y_0) of the linear-Gaussian model (:func:`_dense`)."""
    _, _, mean_y, cov_y, _ = _dense(y, d, normal, times, sigma, f)
    whole = multivariate_normal(mean_y, cov_y).logpdf(y.ravel())
    first = multivariate_normal(mean_y[:2], cov_y[:2, :2]).logpdf(y[0])
    return whole - first


def _random_walk(rng: np.random.Generator, J: int):
    """Sample times, the body's displacements, the path's normals and the recorded samples
    of a J-interval walk."""
    times = np.cumsum(np.r_[0.0, rng.uniform(0.25, 0.35, J)])
    d = rng.normal(0, 0.3, (J, 2))
    normal = rng.normal(size=(J + 1, 2))
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    y = np.cumsum(np.r_[[[0.0, 0.0]], d], axis=0) + rng.normal(0, 0.02, (J + 1, 2))
    return times, d, normal, y


@pytest.mark.parametrize("shifted", [False, True])
def test_the_filter_of_one_chain_is_the_exact_gaussian_likelihood(shifted):
    """With one candidate per interval the filter is a Kalman filter: its likelihood equals
    the linear-Gaussian model's, computed from one dense covariance, plus the policy's
    (uniform) log probabilities; with the sequences walked between other points than the
    recorded samples (``shift``), it is still the likelihood of the recorded samples."""
    rng = np.random.default_rng(1)
    J = 12
    times, d, normal, y = _random_walk(rng, J)
    sigma, f = 0.006, 0.9
    walked = y.copy()
    if shifted:
        walked[1:] += rng.normal(0, 0.01, (J, 2))  # the first stays: the chain starts there
    c = _chain(walked, d, normal, times)
    arrays = tracking_arrays([c], lambda s: np.zeros((len(s), 3, A)), f, shift=[y - walked])
    got = float(tracking_log_likelihood(arrays, np.ones(3) / 3, 10.0, None, sigma))
    want = _reference(y, d, normal, times, sigma, f) + J * -np.log(A)
    assert got == pytest.approx(want, abs=2e-3 * J)
    # and it is not the likelihood at another frequency or noise
    other = tracking_arrays([c], lambda s: np.zeros((len(s), 3, A)), 1.4, shift=[y - walked])
    assert abs(float(tracking_log_likelihood(other, np.ones(3) / 3, 10.0, None, sigma)) - want) > 1
    assert abs(_reference(y, d, normal, times, 2 * sigma, f) + J * -np.log(A) - want) > 1


def test_the_filtered_body_and_its_sd_are_the_gaussian_conditionals():
    """With one candidate per interval, the filtered body at each sample and its sd per
    axis are the mean and covariance of the body given the samples so far, conditioned in
    the dense joint Gaussian; at the first sample, the sample itself with the prior's sd."""
    J = 8
    times, d, normal, y = _random_walk(np.random.default_rng(3), J)
    sigma, f = 0.006, 0.9
    c = _chain(y, d, normal, times)
    arrays = tracking_arrays([c], lambda s: np.zeros((len(s), 3, A)), f)
    est = {"w": np.ones(3) / 3, "eta": 10.0, "action_bias": None}
    (body,), (sd,) = filtered_body(arrays, [y], est, sigma)
    mean_x, cov_x, mean_y, cov_y, H = _dense(y, d, normal, times, sigma, f)
    cov_xy = cov_x @ H.T
    assert np.allclose(body[0], y[0]) and sd[0] == pytest.approx(
        np.sqrt(SWAY_PRIOR_M**2 / 2 + sigma**2)
    )
    for j in range(1, J + 1):
        seen = np.arange(2 * (j + 1))
        p = slice(4 * j, 4 * j + 2)
        gain = np.linalg.solve(cov_y[np.ix_(seen, seen)], cov_xy[p, seen].T).T
        want_mean = mean_x[p] + gain @ (y[: j + 1].ravel() - mean_y[seen])
        want_cov = cov_x[p, p] - gain @ cov_xy[p, seen].T
        assert np.allclose(body[j], want_mean, atol=2e-4)
        assert sd[j] == pytest.approx(np.sqrt(np.trace(want_cov) / 2), rel=0.02)
    assert np.all(sd[1:] < sd[0])


def test_the_laplace_draws_follow_the_inverse_hessian(qtables):
    """On a small sparse recording: the draws' covariance in the unconstrained coordinates
    is the inverse of the negative log likelihood's Hessian, here taken by finite
    differences of its gradient (not by JAX's Hessian), and the draws centre on the
    estimate."""
    from bayes_modirl.workflow.simulate import simulate_study
    from bayes_modirl.world.config import WorldConfig
    from bayes_modirl.world.sparse import candidate_sequences
    from bayes_modirl.world.tracker import Tracker, record

    study = simulate_study([0.5, 0.3, 0.2], 30.0, n_trials=2, n_steps=300, seed=2, qtables=qtables)
    ep = study.episodes
    candidates = []
    for i in range(2):
        t, xy = record(ep.xy[i], 0.1, Tracker(rate_hz=3.3), np.random.default_rng(i))
        candidates.append(
            candidate_sequences(
                t, xy, study.layouts[i], WorldConfig(), 300, float(ep.heading[i, 0])
            )
        )
    arrays = latent_arrays(candidates, qtables.features)
    est = fit_latent_map(arrays, bias=False, sigma=0.035)
    draws = laplace_draws(arrays, est, bias=False, sigma=0.035, draws=20000, seed=0)
    assert draws["w"].shape == (20000, 3) and np.allclose(draws["w"].sum(axis=1), 1.0)
    x = est["x"]
    data = device_arrays(arrays)

    def grad(v: np.ndarray) -> np.ndarray:
        return np.asarray(_negative_value_and_grad(np.float32(v), data, False, 0.035)[1], float)

    h = 1e-2
    H = np.stack([(grad(x + h * e) - grad(x - h * e)) / (2 * h) for e in np.eye(len(x))])
    cov = np.linalg.inv((H + H.T) / 2)
    lw = np.log(draws["w"])
    z = np.column_stack([lw[:, 0] - lw[:, 2], lw[:, 1] - lw[:, 2], np.log(draws["eta"])])
    assert np.all(np.abs(x[:2]) < 3)  # interior weights
    assert np.allclose(z.mean(axis=0), x, atol=4 * np.sqrt(np.diag(cov) / 20000) + 1e-3)
    scale = np.sqrt(np.outer(np.diag(cov), np.diag(cov)))
    assert np.all(np.abs(np.cov(z.T) - cov) < 0.05 * scale)


def test_a_trial_with_several_lattice_offsets_has_their_mean_likelihood(qtables):
    """A trial with candidate sets at two lattice offsets has the log of the mean of their
    likelihoods (each computed from its own arrays), a trial with one set its likelihood;
    the gradient in η is the reference's by finite differences, and each set's likelihood
    is reported in order."""
    import jax

    from bayes_modirl.inference.tracking import set_log_likelihoods
    from bayes_modirl.workflow.simulate import simulate_study

    study = simulate_study([0.5, 0.3, 0.2], 30.0, n_trials=2, n_steps=120, seed=4, qtables=qtables)
    ep = study.episodes
    unit = np.deg2rad(15.0) / 12

    def cand(i: int, offset: float):
        return _recorded_candidates(study, i, offset, 120)

    true0, true1 = (float(ep.heading[i, 0]) for i in range(2))
    sets = [cand(0, true0), cand(0, true0 + 2 * unit), cand(1, true1)]
    f, sigma, w = 0.9, 0.01, np.array([0.5, 0.3, 0.2])
    mixed = tracking_arrays(sets, qtables.features, f, groups=[0, 0, 1])

    def alone(c, eta):
        arrays = tracking_arrays([c], qtables.features, f)
        return float(tracking_log_likelihood(arrays, w, eta, None, sigma))

    def reference(eta: float) -> float:
        a, b, c = (alone(s, eta) for s in sets)
        return float(np.logaddexp(a, b) - np.log(2) + c)

    ell = [alone(s, 30.0) for s in sets]
    assert abs(ell[0] - ell[1]) > 0.5  # the offsets differ, so the mean is not either
    got = float(tracking_log_likelihood(mixed, w, 30.0, None, sigma))
    assert got == pytest.approx(reference(30.0), abs=0.05)
    est = {"w": w, "eta": 30.0, "action_bias": None}
    assert np.allclose(set_log_likelihoods(mixed, est, sigma), ell, atol=0.05)
    grad = jax.grad(lambda e: tracking_log_likelihood(mixed, w, e, None, sigma))(30.0)
    fd = (reference(31.0) - reference(29.0)) / 2
    assert float(grad) == pytest.approx(fd, rel=0.02, abs=0.05)


def test_weighting_a_trial_out_is_fitting_the_others_alone(qtables):
    """Held-out folds run on the whole walker's arrays with interval weights: a trial
    weighted 0 adds nothing, so the log likelihood (and its gradient) is that of the other
    trials' own arrays, and a trial weighted 1 alone scores it as its own arrays do; in
    the filter (two lattice offsets of trial 0 summed over) and with every interval
    started at its sample (:func:`latent_log_likelihood`)."""
    import jax

    from bayes_modirl.inference.latent import latent_log_likelihood, padded, weighted_trials
    from bayes_modirl.workflow.simulate import simulate_study

    study = simulate_study([0.5, 0.3, 0.2], 30.0, n_trials=3, n_steps=60, seed=6, qtables=qtables)
    unit = np.deg2rad(15.0) / 12

    def cand(i: int, offset: float = 0.0):
        return _recorded_candidates(study, i, float(study.episodes.heading[i, 0]) + offset, 60)

    sets, groups = [cand(0), cand(0, 2 * unit), cand(1), cand(2)], [0, 0, 1, 2]
    w, sigma, bias = np.array([0.5, 0.3, 0.2]), 0.01, np.array([0.3, -0.1, 0.2, 0.0, -0.4])
    whole = tracking_arrays(sets, qtables.features, 0.9, groups=groups)

    def ell(arrays, eta=30.0):
        return float(tracking_log_likelihood(arrays, w, eta, bias, sigma))

    others = tracking_arrays([sets[0], sets[1], sets[3]], qtables.features, 0.9, groups=[0, 0, 1])
    alone = tracking_arrays([sets[2]], qtables.features, 0.9)
    out = weighted_trials(whole, np.array([1.0, 0.0, 1.0]))
    assert abs(ell(whole) - ell(others)) > 1.0  # trial 1 counts in the whole
    assert ell(out) == pytest.approx(ell(others), abs=0.02)
    assert ell(weighted_trials(whole, np.array([0.0, 1.0, 0.0]))) == pytest.approx(
        ell(alone), abs=0.02
    )
    grads = [
        float(jax.grad(lambda e, a=a: tracking_log_likelihood(a, w, e, bias, sigma))(30.0))
        for a in (out, others)
    ]
    assert grads[0] == pytest.approx(grads[1], rel=1e-3, abs=1e-3)
    # every interval started at its sample: one candidate set per trial
    flat = padded(latent_arrays([sets[0], sets[2], sets[3]], qtables.features))
    two = padded(latent_arrays([sets[0], sets[3]], qtables.features))

    def lat(arrays):
        return float(latent_log_likelihood(arrays, w, 30.0, bias, 0.05))

    assert abs(lat(flat) - lat(two)) > 1.0
    assert lat(weighted_trials(flat, np.array([1.0, 0.0, 1.0]))) == pytest.approx(
        lat(two), abs=0.02
    )
