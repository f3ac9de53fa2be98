"""What drove each decision: a fit's step-by-step table, and its picture.

:func:`explain` (``StudyFit.explain``, ``bayes-modirl explain``) computes, for every step of
the steps a fit was made from, the posterior mean probability of each action and of the one
chosen (with an interval over the draws), each module's credit for the choice, the driver
and the surprise (:func:`~bayes_modirl.inference.explain.explain_steps`), with each
subject's own draws (pooled, by subject, hierarchical or sparse fits; a point estimate is
one draw). :func:`plot_explain` draws one trial: the walked path over the layout, each step
coloured by its driver and the surprising ones marked, and the credits over the trial.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from bayes_modirl.errors import InputError
from bayes_modirl.workflow.io import state_columns, steps_world
from bayes_modirl.world.config import WorldConfig
from bayes_modirl.world.qtables import QTables, load_qtables

if TYPE_CHECKING:
    from bayes_modirl.workflow.fit import StudyFit

__all__ = ["SURPRISING", "explain", "plot_explain"]

#: A step is marked surprising in :func:`plot_explain` when the model gave the chosen action
#: less than this probability.
SURPRISING = 0.1


def explain(
    result: StudyFit,
    steps: pd.DataFrame | str | Path,
    *,
    qtables: QTables | None = None,
    ci_prob: float = 0.94,
) -> pd.DataFrame:
    """Every step's probabilities, credits, driver and surprise under a fit's posterior.

    Parameters
    ----------
    result
        A fit (:func:`~bayes_modirl.workflow.fit.fit`, ``fit_sparse``, or
        :func:`~bayes_modirl.workflow.fit.load_fit`).
    steps
        The encoded steps of the fit's subjects (a table or a ``steps.csv``, whose recorded
        world must be the fit's).
    qtables
        The fit's Q-tables; needed only when the fit's came from a file (default: those of
        the fit's world).
    ci_prob
        Probability of the interval of ``p_chosen`` over the draws (equal-tailed).

    Returns
    -------
    pandas.DataFrame
        One row per step: ``subject, trial, step, action``, ``p_<a>`` per action ``a``,
        ``p_chosen`` with ``p_chosen_low`` / ``p_chosen_high``, ``credit_<module>`` per
        module and ``credit_bias`` (``η wₙ (Q₁⁽ⁿ⁾(sₙ, a) − mean over actions)`` and the
        bias's share, posterior means), ``driver`` (the module, or ``"bias"``, with the
        largest credit) and ``surprise`` (``−log p_chosen``). A fit with free γ is
        explained with the Q-tables at each subject's posterior mean γ.

    Raises
    ------
    InputError
        When the steps do not belong to the fit: another world, other modules, subjects
        the fit does not have, or another number of steps than a subject's fit.
    """
    qtables = _fit_qtables(result, qtables)
    table = _fit_steps(result, steps, qtables)
    pooled = len(result.fits) == 1 and result.fits[0].subject is None
    fitted = {f.subject: f for f in result.fits}
    subjects = list(dict.fromkeys(table["subject"].astype(str)))
    missing = [s for s in subjects if s not in fitted] if not pooled else []
    if missing:
        raise InputError(
            f"steps: subject(s) {', '.join(missing)} are not in the fit (its subjects: "
            f"{', '.join(map(str, fitted))}); explain the steps the fit was made from"
        )
    groups = [(None, table)] if pooled else [(s, table[table["subject"] == s]) for s in subjects]
    parts = [_explained(result, fitted[s], rows, qtables, ci_prob) for s, rows in groups]
    return pd.concat(parts, ignore_index=True)


def _fit_qtables(result: StudyFit, qtables: QTables | None) -> QTables:
    if qtables is not None:
        if tuple(qtables.modules) != tuple(result.modules):
            raise InputError(
                f"Q-tables of modules {', '.join(qtables.modules)} for a fit of modules "
                f"{', '.join(result.modules)}"
            )
        return qtables
    if result.world is None:
        raise InputError(
            f"the fit's Q-tables came from a file ({result.qtables_source}); pass them "
            "(qtables=, --qtables)"
        )
    return load_qtables(WorldConfig.from_dict(result.world))


def _fit_steps(result: StudyFit, steps: pd.DataFrame | str | Path, q: QTables) -> pd.DataFrame:
    """The steps, read and checked against the fit's world and modules."""
    from bayes_modirl.workflow.fit import _read_steps

    if isinstance(steps, str | Path):
        recorded = steps_world(steps)
        if recorded is not None and q.config is not None and recorded.key() != q.config.key():
            raise InputError(
                f"{steps}: the steps were encoded under another world (modules "
                f"{', '.join(recorded.module_names)}; key {recorded.key()}) than the fit's "
                f"(modules {', '.join(result.modules)}; key {q.config.key()})"
            )
    return _read_steps(steps, q)


def _explained(
    result: StudyFit, fit: Any, rows: pd.DataFrame, q: QTables, ci_prob: float
) -> pd.DataFrame:
    """One fit's steps explained with its draws."""
    from bayes_modirl.inference.explain import BIAS, explain_steps

    s = fit.summary
    if not result.method.startswith("sparse-") and s.get("n_steps") not in (None, len(rows)):
        who = "the pooled fit" if fit.subject is None else f"subject {fit.subject}'s fit"
        raise InputError(
            f"steps: {len(rows)} steps of {'all subjects' if fit.subject is None else fit.subject}"
            f", but {who} was made from {s['n_steps']}; explain the steps the fit was made from"
        )
    if s.get("gamma") is not None:
        from bayes_modirl.workflow.fit import parse_gamma, with_gamma

        q = with_gamma(q, parse_gamma(list(s["gamma"]["mean"]), q.modules))[0]
    F = q.features(rows[state_columns(q.modules)].to_numpy())
    actions = rows["action"].to_numpy()
    w, eta, bias = _draws(result, fit)
    e = explain_steps(F, actions, w, eta, bias, ci_prob=ci_prob)
    names = [*q.modules, BIAS]
    out = rows[["subject", "trial", "step", "action"]].reset_index(drop=True).copy()
    for a in range(e["p"].shape[1]):
        out[f"p_{a}"] = e["p"][:, a]
    for k in ("p_chosen", "p_chosen_low", "p_chosen_high"):
        out[k] = e[k]
    for n, m in enumerate(q.modules):
        out[f"credit_{m}"] = e["credit"][:, n]
    out["credit_bias"] = e["credit_bias"]
    out["driver"] = [names[i] for i in e["driver"]]
    out["surprise"] = e["surprise"]
    return out


def _draws(result: StudyFit, fit: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """A fit's draws of the weights (S, N), η (S,) and the bias (S, A) or ``None``: the
    subject's posterior in a hierarchical fit, the estimate as one draw without draws."""
    from bayes_modirl.workflow.predict import posterior_action_bias, posterior_draws

    dt = result.datatree if result.datatree is not None else fit.datatree
    s = fit.summary
    if dt is None or "posterior" not in dt.children or "w" not in dt["posterior"].dataset:
        bias = s.get("action_bias")
        return (
            np.asarray([s["weights"]["mean"]], float),
            np.asarray([s["eta"]["mean"] if s.get("eta") else float(dt.attrs["eta"])], float),
            None if bias is None else np.asarray([bias["mean"]], float),
        )
    every = {"subject": fit.subject, "n": sys.maxsize}  # all draws (in a shuffled order)
    w, eta = posterior_draws(dt, **every)
    return w, eta, posterior_action_bias(dt, **every)


def plot_explain(
    explained: pd.DataFrame,
    subject: str,
    trial: Any,
    *,
    path: pd.DataFrame | None = None,
    layout: pd.DataFrame | None = None,
) -> Figure:
    """One trial of :meth:`~bayes_modirl.StudyFit.explain`'s table: the credits over the
    steps, and the path.

    Parameters
    ----------
    explained
        The table of :meth:`~bayes_modirl.StudyFit.explain`.
    subject, trial
        The trial to draw.
    path
        The trial's positions, ``x, y`` per step (e.g. the rows of its
        ``trajectories.csv``, one per model step); drawn with each step coloured by its
        driver and the surprising steps (``p_chosen`` below :data:`SURPRISING`) ringed.
    layout
        The trial's rows of ``layout.csv``, drawn under the path.

    Returns
    -------
    matplotlib.figure.Figure
    """
    rows = explained[
        (explained["subject"].astype(str) == str(subject))
        & (explained["trial"].astype(str) == str(trial))
    ]
    if rows.empty:
        raise InputError(f"no steps of subject {subject}, trial {trial} in the table")
    credits = [c for c in rows.columns if c.startswith("credit_")]
    names = [c.removeprefix("credit_") for c in credits]
    colours = {n: f"C{i}" for i, n in enumerate(names)}
    fig = Figure(figsize=(11, 6.4) if path is not None else (11, 3.6), layout="constrained")
    axes = fig.subplots(2, 1, height_ratios=[1, 1.3]) if path is not None else [fig.subplots()]
    strip = axes[-1]
    step = rows["step"].to_numpy()
    for c, n in zip(credits, names, strict=True):
        strip.plot(step, rows[c].to_numpy(), color=colours[n], lw=1.2, label=n)
    surprising = rows["p_chosen"].to_numpy() < SURPRISING
    strip.scatter(step[surprising], np.zeros(surprising.sum()), marker="x", color="k",
                  zorder=3, label=f"p_chosen < {SURPRISING:g}")  # fmt: skip
    strip.axhline(0, color="0.6", lw=0.6)
    strip.set(xlabel="step", ylabel="credit (logit above the mean action)",
              title=f"subject {subject}, trial {trial}: what drove each step")  # fmt: skip
    strip.legend(fontsize=8, ncol=2)
    if path is not None:
        ax = axes[0]
        if layout is not None:
            from bayes_modirl.workflow.plots import draw_layout

            draw_layout(ax, layout)
        xy = path[["x", "y"]].to_numpy()[: len(rows)]
        ax.plot(xy[:, 0], xy[:, 1], color="0.7", lw=0.8, zorder=1)
        drivers = rows["driver"].to_numpy()[: len(xy)]
        for n in names:
            at = drivers == n
            ax.scatter(xy[at, 0], xy[at, 1], s=10, color=colours[n], label=n, zorder=2)
        ring = surprising[: len(xy)]
        ax.scatter(xy[ring, 0], xy[ring, 1], s=60, facecolors="none", edgecolors="k",
                   lw=0.8, zorder=3, label="surprising")  # fmt: skip
        pad = 1.5
        ax.set_xlim(xy[:, 0].min() - pad, xy[:, 0].max() + pad)
        ax.set_ylim(xy[:, 1].min() - pad, xy[:, 1].max() + pad)
        ax.set(aspect="equal", xlabel="x (m)", ylabel="y (m)", title="driver of each step")
        ax.legend(fontsize=8, loc="upper left", ncol=len(names) + 1)
    return fig
