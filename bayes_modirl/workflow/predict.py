"""Posterior prediction: walks in new (or the observed) layouts, and action-frequency checks.

* :func:`predict_walks` — simulate the walker with weights and η (and, when the fit has one,
  the action bias: :func:`posterior_action_bias`) drawn from a posterior, in any layout: the
  paper's promise of predicting behaviour in novel configurations.
* :func:`action_frequency_check` / :func:`plot_action_frequencies` — how often each action
  was taken per bearing bin of each module, observed against the posterior predictive
  distribution (expected frequency and a 94 % band from simulated actions).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import xarray as xr
from matplotlib.figure import Figure

from bayes_modirl.workflow.io import state_columns
from bayes_modirl.workflow.plots import save
from bayes_modirl.world.layout import Layout
from bayes_modirl.world.qtables import QTables
from bayes_modirl.world.walker import simulate


def posterior_draws(
    dt: xr.DataTree, *, subject: str | None = None, n: int = 20, seed: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Random posterior draws of the weights and η of one subject (or a single fit).

    Returns
    -------
    weights : numpy.ndarray
        Shape (n, N).
    eta : numpy.ndarray
        Shape (n,); the fixed η repeated when it was not inferred.
    """
    post = _posterior(dt, subject)
    w = post["w"].stack(sample=("chain", "draw")).transpose("sample", "module").values
    if "eta" in post:
        eta = post["eta"].stack(sample=("chain", "draw")).values
    else:
        eta = np.full(len(w), float(dt.attrs["eta"]))
    idx = _draw_index(len(w), n, seed)
    return w[idx], eta[idx]


def posterior_action_bias(
    dt: xr.DataTree, *, subject: str | None = None, n: int = 20, seed: int = 0
) -> np.ndarray | None:
    """The action bias of the same draws as :func:`posterior_draws` (same ``n`` and ``seed``).

    Returns
    -------
    numpy.ndarray or None
        Shape (n, A); ``None`` when the fit has no action bias.
    """
    post = _posterior(dt, subject)
    if "action_bias" not in post:
        return None
    b = post["action_bias"].stack(sample=("chain", "draw")).transpose("sample", "action").values
    return b[_draw_index(len(b), n, seed)]


def _posterior(dt: xr.DataTree, subject: str | None) -> xr.Dataset:
    post = dt["posterior"].dataset
    if subject is not None and "subject" in post["w"].dims:
        post = post.sel(subject=subject)
    return post


def _draw_index(total: int, n: int, seed: int) -> np.ndarray:
    """Which of ``total`` draws to use: ``n`` distinct, chosen by ``seed``."""
    return np.random.default_rng(seed).choice(total, size=min(n, total), replace=False)


def predict_walks(
    weights: np.ndarray,
    eta: np.ndarray,
    layout: Layout,
    qtables: QTables,
    *,
    n_steps: int = 300,
    seed: int = 0,
    start_xy: np.ndarray | None = None,
    start_heading: float | None = None,
    action_bias: np.ndarray | None = None,
) -> pd.DataFrame:
    """Walks of the walker with each posterior draw, all in one layout.

    Parameters
    ----------
    weights, eta
        Draws, shapes (D, N) and (D,).
    layout
        The layout (e.g. a new one from :func:`~bayes_modirl.world.layout.sample_layout`).
    qtables
        Unit Q-tables.
    n_steps
        Steps per walk.
    seed
        Seed of the simulated choices.
    start_xy, start_heading
        Common starting pose (2,) and heading; default: the walkway's start.
    action_bias
        The draws' action bias, shape (D, A) (:func:`posterior_action_bias`); default none.

    Returns
    -------
    pandas.DataFrame
        ``draw, step, x, y`` with ``n_steps + 1`` rows per draw.
    """
    D = len(weights)
    kw = {}
    if start_xy is not None and start_heading is not None:
        kw = {
            "start_xy": np.broadcast_to(np.asarray(start_xy, float), (D, 2)),
            "start_heading": np.full(D, float(start_heading)),
        }
    rng = np.random.default_rng(seed)
    ep = simulate([layout] * D, weights, eta, qtables, n_steps, rng, action_bias=action_bias, **kw)
    return pd.DataFrame(
        {
            "draw": np.repeat(np.arange(D), n_steps + 1),
            "step": np.tile(np.arange(n_steps + 1), D),
            "x": ep.xy[..., 0].ravel(),
            "y": ep.xy[..., 1].ravel(),
        }
    )


def action_frequency_check(
    steps: pd.DataFrame,
    weights: np.ndarray,
    eta: np.ndarray,
    qtables: QTables,
    *,
    seed: int = 0,
    action_bias: np.ndarray | None = None,
) -> pd.DataFrame:
    """Observed and posterior-predictive action frequencies per bearing bin of each module.

    For every module, steps are grouped by the module's bearing (heading) bin; the observed
    frequency of each action is set beside its posterior predictive distribution: the
    expected frequency under the draws and a 94 % band of frequencies of actions simulated at
    the observed states (one simulated set per draw).

    Parameters
    ----------
    steps
        One subject's validated steps.
    weights, eta
        Posterior draws, shapes (D, N) and (D,).
    qtables
        Unit Q-tables.
    seed
        Seed of the simulated actions.
    action_bias
        The draws' action bias, shape (D, A) (:func:`posterior_action_bias`); default none.

    Returns
    -------
    pandas.DataFrame
        ``module, bin, action, n, observed, expected, low, high``.
    """
    states = steps[state_columns(qtables.modules)].to_numpy()
    F = qtables.features(states)  # (T, N, A)
    logits = eta[:, None, None] * np.einsum("tna,dn->dta", F, weights)
    if action_bias is not None:
        logits = logits + np.asarray(action_bias, float)[:, None, :]
    logits -= logits.max(axis=-1, keepdims=True)
    p = np.exp(logits)
    p /= p.sum(axis=-1, keepdims=True)  # (D, T, A)
    rng = np.random.default_rng(seed)
    u = rng.uniform(size=p.shape[:2])[..., None]
    sim = (np.cumsum(p, axis=-1) < u).sum(axis=-1)  # (D, T)
    sim = np.minimum(sim, p.shape[-1] - 1)
    obs = steps["action"].to_numpy()
    nh = qtables.config.n_heading_bins
    A = p.shape[-1]
    rows = []
    for n, m in enumerate(qtables.modules):
        b = states[:, n] % nh
        for k in range(nh):
            sel = b == k
            cnt = int(sel.sum())
            if cnt == 0:
                continue
            freq_sim = np.stack([(sim[:, sel] == a).mean(axis=1) for a in range(A)], axis=1)
            for a in range(A):
                rows.append(
                    {
                        "module": m,
                        "bin": k,
                        "action": a,
                        "n": cnt,
                        "observed": float(np.mean(obs[sel] == a)),
                        "expected": float(p[:, sel, a].mean()),
                        "low": float(np.quantile(freq_sim[:, a], 0.03)),
                        "high": float(np.quantile(freq_sim[:, a], 0.97)),
                    }
                )
    return pd.DataFrame(rows)


def plot_action_frequencies(
    check: pd.DataFrame,
    qtables: QTables,
    path: Path | str | None = None,
    *,
    title: str = "posterior predictive check: action frequencies by bearing bin",
) -> Figure:
    """Draw :func:`action_frequency_check`: a panel per module and action.

    Dots are observed frequencies (size ∝ number of steps in the bin); the line and band are
    the posterior predictive expectation and its 94 % band.
    """
    cfg = qtables.config
    modules = list(dict.fromkeys(check["module"]))
    A = cfg.n_actions
    fig = Figure(figsize=(2.4 * A, 2.0 * len(modules) + 0.8), layout="constrained")
    axes = np.atleast_2d(fig.subplots(len(modules), A, sharex=True, sharey=True, squeeze=False))
    edges = np.linspace(-cfg.heading_limit_deg, cfg.heading_limit_deg, cfg.n_heading_bins + 1)
    centres = (edges[:-1] + edges[1:]) / 2
    for i, m in enumerate(modules):
        for a in range(A):
            ax = axes[i, a]
            d = check[(check["module"] == m) & (check["action"] == a)]
            x = centres[d["bin"].to_numpy()]
            ax.fill_between(x, d["low"], d["high"], color="C1", alpha=0.3, lw=0)
            ax.plot(x, d["expected"], color="C1", lw=1.5)
            size = 60 * d["n"].to_numpy() / max(1, check["n"].max())
            ax.scatter(x, d["observed"], s=8 + size, color="k", zorder=3)
            if i == 0:
                ax.set_title(cfg.action_labels[a], fontsize=9)
            if a == 0:
                ax.set_ylabel(f"{m}\nP(action)")
            if i == len(modules) - 1:
                ax.set_xlabel("bearing or walkway direction (deg)", fontsize=8)
    fig.suptitle(title)
    return save(fig, path)
