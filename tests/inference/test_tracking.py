"""The likelihood with the walker's body and gait hidden (inference/tracking.py), and the
Laplace approximation of the sparse fits (inference/latent.py)."""

import numpy as np
import pytest
from scipy.stats import multivariate_normal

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
    tracking_arrays,
    tracking_log_likelihood,
)
from bayes_modirl.world.sparse import Candidates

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
        times=times,
        normal=normal,
        window=1,
        n_steps=J,
        offset=0.0,
    )


def _reference(y, d, normal, times, sigma, f) -> float:
    """log p(y_1..y_J | y_0) of the linear-Gaussian model, by one dense covariance: body
    p_{j+1} = p_j + d_j + drift, an oscillator (g, h) turning by 2πfΔt, y_j = p_j + g_j n_j
    + noise; a vague prior on p_0 (sd 100 m) and N(0, a²) on (g_0, h_0)."""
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
    mean_y = H @ mean
    whole = multivariate_normal(mean_y, cov_y).logpdf(y.ravel())
    first = multivariate_normal(mean_y[:2], cov_y[:2, :2]).logpdf(y[0])
    return whole - first


@pytest.mark.parametrize("shifted", [False, True])
def test_the_filter_of_one_chain_is_the_exact_gaussian_likelihood(shifted):
    """With one candidate per interval the filter is a Kalman filter: its likelihood equals
    the linear-Gaussian model's, computed from one dense covariance, plus the policy's
    (uniform) log probabilities; with the sequences walked between other points than the
    recorded samples (``shift``), it is still the likelihood of the recorded samples."""
    rng = np.random.default_rng(1)
    J = 12
    times = np.cumsum(np.r_[0.0, rng.uniform(0.25, 0.35, J)])
    d = rng.normal(0, 0.3, (J, 2))
    normal = rng.normal(size=(J + 1, 2))
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    sigma, f = 0.006, 0.9
    y = np.cumsum(np.r_[[[0.0, 0.0]], d], axis=0) + rng.normal(0, 0.02, (J + 1, 2))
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
