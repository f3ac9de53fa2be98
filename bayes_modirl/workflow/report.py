"""Pictures of fitted posteriors: forest plot, the simplex, group differences, predictions.

Every function takes a fit's DataTree (or a :class:`~bayes_modirl.workflow.fit.StudyFit`),
returns a :class:`matplotlib.figure.Figure` and saves it as PNG when given a ``path``.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pandas as pd
import xarray as xr
from matplotlib.figure import Figure

from bayes_modirl.workflow.plots import save

MODULE_COLORS = {"target": "#e377c2", "obstacle": "#1f77b4", "walkway": "#7f7f7f"}


def hdi_interval(x: np.ndarray, prob: float) -> tuple[float, float]:
    """Narrowest interval holding ``prob`` of the draws ``x`` (any shape, pooled): ArviZ's
    highest-density interval, the one of the summaries
    (:mod:`~bayes_modirl.inference.summary`)."""
    from arviz_stats.base import array_stats

    low, high = array_stats.hdi(np.ravel(x), prob)
    return float(low), float(high)


def plot_forest(
    summary: pd.DataFrame,
    path: Path | str | None = None,
    *,
    truth: Mapping[str, Mapping[str, float]] | None = None,
    title: str = "module weights per subject (posterior mean and interval)",
) -> Figure:
    """Forest plot of every subject's (and population's) weights, one panel per module.

    When the fits inferred the discount factors (``gamma_mean`` in the table), a second row
    of panels shows each module's γ the same way.

    Parameters
    ----------
    summary
        :meth:`StudyFit.summary` table (``subject, module, mean, hdi_low, hdi_high``, and
        optionally ``gamma_mean, gamma_hdi_low, gamma_hdi_high``).
    path
        Optional PNG destination.
    truth
        Optional true weights ``{subject: {module: w}}``, drawn as crosses.
    title
        Figure title.
    """
    modules = list(dict.fromkeys(summary["module"]))
    subjects = list(dict.fromkeys(summary["subject"]))
    gamma = "gamma_mean" in summary.columns and summary["gamma_mean"].notna().any()
    panels = [("", "weight", (0, 1))]
    if gamma:
        panels.append(("gamma_", "discount factor γ", (0.5, 1)))
    fig = Figure(
        figsize=(3.4 * len(modules), len(panels) * (0.32 * len(subjects) + 1.0) + 0.4),
        layout="constrained",
    )
    grid = np.atleast_2d(fig.subplots(len(panels), len(modules), sharey=True, squeeze=False))
    y = np.arange(len(subjects))[::-1]
    pop = np.array([s.startswith("population") for s in subjects])
    for axes, (prefix, label, xlim) in zip(grid, panels, strict=True):
        for ax, m in zip(axes, modules, strict=True):
            rows = summary[summary["module"] == m].set_index("subject").loc[subjects]
            mean = rows[f"{prefix}mean"].astype(float)
            color = MODULE_COLORS.get(m, "C0")
            ax.hlines(y, rows[f"{prefix}hdi_low"], rows[f"{prefix}hdi_high"], color=color, lw=2)
            ax.plot(mean, y, "o", color=color, ms=4)
            ax.plot(mean[pop], y[pop], "D", color="k", ms=6)
            if truth and not prefix:
                t = [truth.get(s, {}).get(m, np.nan) for s in subjects]
                ax.plot(t, y, "x", color="k", ms=6, label="truth")
            if xlim is not None:
                ax.set_xlim(*xlim)
            ax.set_title(m if not prefix else f"{m}: γ")
            ax.grid(axis="x", alpha=0.3)
            ax.set_xlabel(label)
        axes[0].set_yticks(y, subjects)
    if truth:
        grid[0, -1].legend(loc="lower right", fontsize=8)
    fig.suptitle(title)
    return save(fig, path)


def plot_horizons(
    fits: xr.DataTree | Mapping[str, xr.DataTree],
    path: Path | str | None = None,
    *,
    truth: Mapping[str, float] | None = None,
    title: str = "posterior of each module's effective horizon 1 / (1 - γ)",
) -> Figure:
    """Posterior of every module's effective horizon ``1 / (1 - γ)``, one panel per module.

    The horizon is the expected number of steps a module looks ahead; the panels draw it on
    a log axis, one histogram per fit, between the horizons of the prior's range. A point
    estimate (``--method mle``) is drawn as a vertical line at its horizon with its 94 %
    Wald interval shaded (where the standard error is defined).

    Parameters
    ----------
    fits
        A fit's DataTree with a free γ (posterior ``gamma`` (chain, draw, module), or a
        point estimate's ``gamma`` (module)), or ``{label: DataTree}`` for several (e.g.
        subjects).
    path
        Optional PNG destination.
    truth
        Optional true ``{module: γ}``, drawn as a vertical line.
    title
        Figure title.

    Raises
    ------
    ValueError
        When no fit has a free γ.
    """
    from scipy.stats import norm

    trees = {"": fits} if isinstance(fits, xr.DataTree) else dict(fits)
    trees = {k: t for k, t in trees.items() if "gamma" in _gamma_group(t)}
    if not trees:
        raise ValueError("no fit with a free gamma (fit with --gamma free)")
    first = next(iter(trees.values()))
    modules = [str(m) for m in _gamma_group(first)["module"].values]
    low = float(first.attrs.get("gamma_low", 0.5))
    high = float(first.attrs.get("gamma_high", 0.99))
    bins = np.geomspace(1 / (1 - low), 1 / (1 - high), 41)
    z = norm.ppf(0.97)
    fig = Figure(figsize=(3.6 * len(modules), 3.0), layout="constrained")
    axes = np.atleast_1d(fig.subplots(1, len(modules), sharey=False))
    for n, (ax, m) in enumerate(zip(axes, modules, strict=True)):
        for j, (label, tree) in enumerate(trees.items()):
            group = _gamma_group(tree)
            g = np.ravel(group["gamma"].isel(module=n).values)
            color = MODULE_COLORS.get(m, "C0") if len(trees) == 1 else f"C{j}"
            if "posterior" in tree.children:
                ax.hist(
                    1 / (1 - g),
                    bins=bins,
                    density=True,
                    histtype="step",
                    color=color,
                    lw=1.5,
                    label=label or None,
                )
                continue
            ax.axvline(1 / (1 - g[0]), color=color, lw=1.5, label=label or "estimate")
            sd = float(group["gamma_sd"].isel(module=n)) if "gamma_sd" in group else np.nan
            if np.isfinite(sd):
                ends = np.clip([g[0] - z * sd, g[0] + z * sd], low, high)
                ax.axvspan(*(1 / (1 - ends)), color=color, alpha=0.2, lw=0)
            ax.set_xlim(bins[0], bins[-1])
        if truth and m in truth:
            ax.axvline(1 / (1 - truth[m]), color="k", ls="--", lw=1, label="truth")
        ax.set_xscale("log")
        ax.set_title(m)
        ax.set_xlabel("horizon 1 / (1 - γ) (steps)")
        ax.set_yticks([])
    if len(trees) > 1 or truth:
        axes[-1].legend(fontsize=7)
    fig.suptitle(title)
    return save(fig, path)


def _gamma_group(tree: xr.DataTree) -> xr.Dataset:
    """The group that holds a fit's γ: ``posterior``, or ``point_estimate`` for an MLE."""
    name = "posterior" if "posterior" in tree.children else "point_estimate"
    return tree[name].dataset


def ternary_xy(w: np.ndarray) -> np.ndarray:
    """Barycentric (…, 3) → 2-D points of an equilateral triangle (target at the top)."""
    corners = np.array([[0.5, np.sqrt(3) / 2], [0.0, 0.0], [1.0, 0.0]])  # target, obst, walk
    return np.asarray(w) @ corners


def plot_simplex(
    dt: xr.DataTree,
    path: Path | str | None = None,
    *,
    variable: str = "pop_w",
    max_draws: int = 1500,
    truth: Mapping[str, np.ndarray] | None = None,
) -> Figure:
    """Posterior draws of weights on the simplex (a ternary plot).

    Parameters
    ----------
    dt
        A fit's DataTree; ``variable`` must have a ``module`` dim of length 3 and optionally
        one other dim (``group`` or ``subject``), drawn in separate colours.
    path
        Optional PNG destination.
    variable
        Posterior variable to draw (``pop_w`` for populations, ``w`` for subjects or a
        single-subject fit).
    max_draws
        At most this many draws per colour.
    truth
        Optional true weight vectors by label, drawn as stars.
    """
    da = dt["posterior"].dataset[variable]
    modules = list(da["module"].values)
    if len(modules) != 3:
        raise ValueError("the simplex plot needs exactly three modules")
    other = [d for d in da.dims if d not in ("chain", "draw", "module")]
    fig = Figure(figsize=(6, 5.4), layout="constrained")
    ax = fig.subplots()
    tri = ternary_xy(np.eye(3))
    ax.fill(tri[:, 0], tri[:, 1], color="#f4f4f4", ec="k", lw=1, zorder=1)
    for k in np.linspace(0.2, 0.8, 4):  # grid lines of constant weight
        for i in range(3):
            a = np.zeros(3)
            a[i] = k
            b = a.copy()
            a[(i + 1) % 3], b[(i + 2) % 3] = 1 - k, 1 - k
            p = ternary_xy(np.stack([a, b]))
            ax.plot(p[:, 0], p[:, 1], color="#cccccc", lw=0.6, zorder=1.5)
    labels = [None] if not other else list(da[other[0]].values)
    rng = np.random.default_rng(0)
    for j, lab in enumerate(labels):
        x = da if lab is None else da.sel({other[0]: lab})
        draws = x.stack(sample=("chain", "draw")).transpose("sample", "module").values
        if len(draws) > max_draws:
            draws = draws[rng.choice(len(draws), max_draws, replace=False)]
        p = ternary_xy(draws)
        ax.scatter(p[:, 0], p[:, 1], s=3, alpha=0.25, color=f"C{j}", label=lab, lw=0, zorder=2)
        c = ternary_xy(draws.mean(axis=0))
        ax.plot(c[0], c[1], "o", color=f"C{j}", mec="k", ms=7, zorder=3)
        if truth is not None and lab in truth:
            t = ternary_xy(np.asarray(truth[lab]))
            ax.plot(t[0], t[1], "*", color=f"C{j}", mec="k", ms=14, zorder=4)
    for (x, y), m, off in zip(tri, modules, [(0, 8), (-10, -14), (10, -14)], strict=True):
        ax.annotate(f"{m} = 1", (x, y), textcoords="offset points", xytext=off, ha="center")
    ax.set_aspect("equal")
    ax.axis("off")
    if other:
        ax.legend(title=other[0], markerscale=4, loc="upper right")
    title = "posterior of the weights on the simplex"
    ax.set_title(title + (" (stars: truth)" if truth else ""))
    return save(fig, path)


def plot_group_difference(dt: xr.DataTree, path: Path | str | None = None) -> Figure:
    """Posterior of the difference of population weights between groups, per module."""
    post = dt["posterior"].dataset
    if "w_diff" not in post:
        raise ValueError("the fit has a single group: no difference to draw")
    diff = post["w_diff"]
    modules = list(diff["module"].values)
    contrasts = list(diff["contrast"].values)
    fig = Figure(figsize=(3.3 * len(modules), 2.6 * len(contrasts)), layout="constrained")
    axes = np.atleast_2d(fig.subplots(len(contrasts), len(modules), squeeze=False))
    for i, c in enumerate(contrasts):
        for j, m in enumerate(modules):
            ax = axes[i, j]
            x = diff.sel(contrast=c, module=m).values.ravel()
            ax.hist(x, bins=50, color=MODULE_COLORS.get(m, "C0"), alpha=0.8)
            ax.axvline(0, color="k", lw=1)
            lo, hi = hdi_interval(x, 0.94)
            ax.axvspan(lo, hi, color="k", alpha=0.08)
            p = float(np.mean(x > 0))
            ax.set_title(f"{m}: {c}\nP(> 0) = {p:.3f}", fontsize=9)
            ax.set_yticks([])
    return save(fig, path)


def plot_predictive_trajectories(
    trajectories: pd.DataFrame,
    layout: pd.DataFrame,
    predicted: pd.DataFrame,
    path: Path | str | None = None,
    *,
    subject: str,
    trials: list[str] | None = None,
) -> Figure:
    """A subject's walks with walks simulated from posterior draws overlaid (thin, orange)."""
    from bayes_modirl.workflow.plots import plot_trajectories

    return plot_trajectories(
        trajectories,
        layout,
        path,
        subject=subject,
        trials=trials,
        overlays=predicted,
        title=f"subject {subject}: observed walk (black) and posterior predictive walks (orange)",
    )
