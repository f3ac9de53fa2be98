"""``bayes-modirl demo``: the main job on the bundled example study.

Encodes the raw trajectories of the bundled study (``EXAMPLE_DIR``, package data), fits the
hierarchical model with one population per group, prints every subject's weights with
intervals, η and R-hat, and the difference between the groups, and writes a report folder:

* ``fit.nc`` (the DataTree), ``summary.csv``, ``fit.json``, ``steps.csv``;
* ``forest.png`` (subject and population weights, with the truth of the synthetic data),
  ``simplex.png`` (population posteriors on the simplex), ``group_difference.png``;
* ``trajectories_<subject>.png`` (observed walks with posterior predictive walks) and
  ``ppc_actions_<subject>.png`` (action frequencies against the posterior predictive) for one
  subject of each group; ``value_functions.png``.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import xarray as xr

from bayes_modirl.workflow import plots, report
from bayes_modirl.workflow.encode import encode_files, layouts_from_table
from bayes_modirl.workflow.example import EXAMPLE_DIR
from bayes_modirl.workflow.fit import fit, read_groups
from bayes_modirl.workflow.io import read_layout, read_trajectories, write_steps
from bayes_modirl.workflow.predict import (
    action_frequency_check,
    plot_action_frequencies,
    posterior_action_bias,
    posterior_draws,
    predict_walks,
)
from bayes_modirl.world.qtables import QTables, load_qtables


def _say(msg: str) -> None:
    print(msg, file=sys.stderr, flush=True)


def _interval(row: pd.Series) -> str:
    return f"{row['mean']:.2f} [{row['hdi_low']:.2f}, {row['hdi_high']:.2f}]"


def subject_table(
    summary: pd.DataFrame, groups: dict[str, str], truth: dict[str, dict] | None
) -> str:
    """The printed per-subject table: weights with intervals, η, R-hat, fit quality (and truth).

    Fit quality (see :mod:`bayes_modirl.inference.fit_quality`): ``log score`` is the
    posterior-mean log predictive density per step with, in brackets, that of predicting
    every step by the action frequencies; ``pseudo-R2`` is McFadden's against uniformly
    random actions; ``accuracy`` the share of steps where the most probable action was taken,
    with the share of the most frequent action in brackets. Empty for a population.
    ``truth`` maps subject (or ``population:<group>``) to its true weights by module.
    """
    rows = []
    for subject, g in summary.groupby("subject", sort=False):
        g = g.set_index("module")
        row = {"subject": subject, "group": groups.get(subject, "")}
        for m in g.index:
            row[m] = _interval(g.loc[m])
        eta = g["eta_mean"].iloc[0]
        row["eta"] = "" if pd.isna(eta) else f"{eta:.1f}"
        rhat = g["r_hat_max"].iloc[0]
        row["r_hat"] = "" if pd.isna(rhat) else f"{rhat:.3f}"
        q = g.iloc[0]
        known = pd.notna(q.get("log_score_per_step"))
        row["log score"] = (
            f"{q['log_score_per_step']:.2f} ({q['marginal_log_score']:.2f})" if known else ""
        )
        row["pseudo-R2"] = f"{q['pseudo_r2']:.2f}" if known else ""
        row["accuracy"] = f"{q['accuracy']:.2f} ({q['baseline_accuracy']:.2f})" if known else ""
        if truth and subject in truth:
            row["true w"] = "(" + ", ".join(f"{v:.2f}" for v in truth[subject].values()) + ")"
        rows.append(row)
    return pd.DataFrame(rows).to_string(index=False)


def difference_table(dt) -> str:
    """The printed group difference: mean, 94 % HDI and P(> 0) per module (the numbers of
    :func:`~bayes_modirl.inference.summary.summarize_contrasts`, as the JSON has them)."""
    from bayes_modirl.inference import summarize_contrasts

    return "\n".join(
        f"  {c['module']:>9} ({c['contrast']}): {c['mean']:+.3f}  94% HDI "
        f"[{c['hdi_low']:+.3f}, {c['hdi_high']:+.3f}]  P(>0) = {c['p_greater_than_zero']:.3f}"
        for c in summarize_contrasts(dt, ci_prob=0.94)
    )


def _predictive_checks(
    data: Path,
    out: Path,
    steps: pd.DataFrame,
    groups: dict[str, str],
    dt: xr.DataTree,
    q: QTables,
    seed: int,
) -> None:
    """One subject per group: its predicted walks beside its recorded trials, and the
    posterior-predictive check of its action frequencies (PNG files in ``out``)."""
    traj = read_trajectories(data / "trajectories.csv")
    lay = read_layout(data / "layout.csv")
    layouts = layouts_from_table(lay)
    per_group = pd.Series(groups)[list(dict.fromkeys(steps["subject"]))]
    shown = per_group.groupby(per_group).head(1).index.tolist()
    for s in shown:
        w, eta = posterior_draws(dt, subject=s, n=20, seed=seed)
        bias = posterior_action_bias(dt, subject=s, n=20, seed=seed)
        mine = traj[traj["subject"] == s]
        trials = list(dict.fromkeys(mine["trial"]))[:2]
        frames = []
        for trial in trials:
            first = mine[mine["trial"] == trial].iloc[:2]
            xy0 = first[["x", "y"]].to_numpy()[0]
            h0 = float(first["heading"].iloc[0]) if "heading" in first else 0.0
            key = (s, trial) if "subject" in lay.columns else (trial,)
            n_steps = int((steps["subject"] == s).sum() / max(1, len(set(mine["trial"]))))
            walks = predict_walks(
                w,
                eta,
                layouts[key],
                q,
                n_steps=n_steps,
                seed=seed,
                start_xy=xy0,
                start_heading=h0,
                action_bias=bias,
            )
            frames.append(walks.assign(subject=s, trial=trial))
        report.plot_predictive_trajectories(
            traj, lay, pd.concat(frames), out / f"trajectories_{s}.png", subject=s, trials=trials
        )
        w, eta = posterior_draws(dt, subject=s, n=200, seed=seed)
        bias = posterior_action_bias(dt, subject=s, n=200, seed=seed)
        check = action_frequency_check(
            steps[steps["subject"] == s], w, eta, q, seed=seed, action_bias=bias
        )
        plot_action_frequencies(
            check, q, out / f"ppc_actions_{s}.png", title=f"subject {s}: " + "action frequencies"
        )


def run_demo(
    out: Path | str = "report",
    *,
    data: Path | str = EXAMPLE_DIR,
    seed: int = 0,
    draws: int = 500,
    warmup: int = 300,
    chains: int = 4,
    max_subjects: int | None = None,
) -> dict:
    """Run the demo; returns the fit's JSON object (also written as ``fit.json``).

    Parameters
    ----------
    out
        Report folder.
    data
        Folder with ``trajectories.csv``, ``layout.csv``, ``subjects.csv`` (and optionally
        ``truth.json``).
    seed, draws, warmup, chains
        NUTS settings.
    max_subjects
        Fit only the first subjects of each group (for a quick run).
    """
    t0 = time.perf_counter()
    out, data = Path(out), Path(data)
    q = load_qtables()
    _say(f"[1/4] encoding {data}/trajectories.csv ...")
    steps, enc = encode_files(data / "trajectories.csv", data / "layout.csv", q.config)
    _say(f"      {enc}")
    groups = read_groups(data / "subjects.csv")
    truth = (
        json.loads((data / "truth.json").read_text()) if (data / "truth.json").exists() else None
    )
    if max_subjects is not None:
        keep = pd.Series(groups).groupby(pd.Series(groups)).head(max_subjects).index
        steps = steps[steps["subject"].isin(keep)].reset_index(drop=True)
    n_subj = steps["subject"].nunique()
    _say(
        f"[2/4] hierarchical NUTS fit: {n_subj} subjects, {len(steps)} steps, "
        f"{chains} chains x ({warmup} warm-up + {draws} draws) ..."
    )
    res = fit(
        steps,
        hierarchical=True,
        groups=groups,
        qtables=q,
        seed=seed,
        draws=draws,
        warmup=warmup,
        chains=chains,
        progress=True,
    )
    dt = res.datatree
    summary = res.summary()
    _say(f"      done in {res.fits[0].seconds:.0f} s")

    _say(f"[3/4] writing {out}/ ...")
    res.save(out)
    write_steps(steps, out / "steps.csv")
    true_w = truth["weights"] if truth else None
    if truth and "group_weights" in truth:
        true_w = {**true_w, **{f"population:{g}": w for g, w in truth["group_weights"].items()}}
    report.plot_forest(summary, out / "forest.png", truth=true_w)
    pop_truth = (
        {g: np.array(list(w.values())) for g, w in truth["group_weights"].items()}
        if truth and "group_weights" in truth
        else None
    )
    report.plot_simplex(dt, out / "simplex.png", truth=pop_truth)
    has_groups = "w_diff" in dt["posterior"].dataset
    if has_groups:
        report.plot_group_difference(dt, out / "group_difference.png")
    plots.plot_value_functions(q, out / "value_functions.png")

    _say("[4/4] posterior predictive walks and action-frequency checks ...")
    _predictive_checks(data, out, steps, groups, dt, q, seed)

    print(f"\nbayes-modirl demo — {data} (synthetic example study: true weights known)\n")
    print(subject_table(summary, groups, true_w))
    if has_groups:
        print("\nDifference of population weights between groups:")
        print(difference_table(dt))
    div = int(dt["sample_stats"].dataset["diverging"].values.sum())
    print(f"\ndivergent transitions: {div}")
    print(f"report written to {out}/ in {time.perf_counter() - t0:.0f} s")
    return res.to_json()
