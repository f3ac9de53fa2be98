"""Gridwalk (the paper's Algorithm 1) against NUTS on the same data, for 3, 5 and 8 modules.

Data with more than three modules
---------------------------------
The walker of the default world has three modules. For N > 3, extra modules are copies of
the target and obstacle modules (same unit Q-tables) that see *other* objects: a second,
third, ... set of targets or obstacles sampled like the first, along the same walkway
(``target-2``, ``obstacle-2``, ``target-3``, ...; targets of each set vanish once touched).
The walks are those of the three-module walker; each extra module's state is computed along
them from its own objects, and every action is then drawn again from the N-module joint
softmax at those states with the true N weights. The posterior conditions on the states, so
this is an exact data set of the N-module model, although an N-module walker would have
walked elsewhere.

What is compared
----------------
For each number of modules and each data set (true weights drawn from a Dirichlet(2) on the
simplex, η known): NUTS (η fixed) and Gridwalk for every grid step δ and both proposals
(``neighbour``, PolicyWalk's local move, and ``uniform``, the printed independence
proposal). Per run: the grid size ``C(1/δ + N − 1, N − 1)``; whether the grid's log
posterior was tabulated; the warm wall time (the first call of each compiled configuration
is made once beforehand and timed separately as ``first_call_seconds``); the smallest bulk
ESS over the weights and ESS per second; the largest R-hat; the mean acceptance; the RMS
error of the posterior mean against the truth and against NUTS's posterior mean; and, where
the grid can be enumerated (at most :data:`MAX_EXACT_POINTS` points), against the exact
grid posterior mean (the Monte Carlo error alone; the distance between the exact grid mean
and NUTS's mean is the discretisation error, ``grid_bias``).
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Sequence
from functools import partial
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from bayes_modirl.world.encoders import encode_object
from bayes_modirl.world.layout import sample_layout
from bayes_modirl.world.qtables import QTables, load_qtables
from bayes_modirl.world.walker import nearest_object, simulate

__all__ = [
    "MAX_EXACT_POINTS",
    "compare_samplers",
    "comparison_sizes",
    "extra_module_data",
    "plot_sampler_comparison",
]

MAX_EXACT_POINTS = 1_000_000
"""Largest grid whose exact posterior is enumerated for reference."""


def _module_names(n_modules: int) -> tuple[str, ...]:
    names = ["target", "obstacle", "walkway"]
    k = 2
    while len(names) < n_modules:
        names += [f"target-{k}", f"obstacle-{k}"]
        k += 1
    return tuple(names[:n_modules])


def _object_states(
    xy: np.ndarray, heading: np.ndarray, objects: np.ndarray, vanish: bool, cfg
) -> np.ndarray:
    """States (B, T) of an object module seeing ``objects`` (B, K, 2) along walks.

    ``xy`` (B, T + 1, 2) and ``heading`` (B, T + 1) are the walks; a vanishing object is
    gone from the step after the walk first comes within the contact radius of it.
    """
    B, T1, _ = xy.shape
    d = np.hypot(*(xy[:, :, None, :] - objects[:, None, :, :]).transpose(3, 0, 1, 2))
    touched = np.where(d[:, 1:] < cfg.contact_radius, np.arange(T1 - 1)[None, :, None], T1)
    gone_after = touched.min(axis=1)  # (B, K)
    states = np.empty((B, T1 - 1), np.int64)
    for t in range(T1 - 1):
        alive = (gone_after >= t) if vanish else np.ones(gone_after.shape, bool)
        dist, bearing = nearest_object(xy[:, t], heading[:, t], objects, alive)
        states[:, t] = encode_object(dist, bearing, cfg)
    return states


def extra_module_data(
    weights: np.ndarray,
    *,
    n_steps: int = 600,
    eta: float = 30.0,
    seed: int = 0,
    qtables: QTables | None = None,
) -> tuple[np.ndarray, np.ndarray, tuple[str, ...]]:
    """A data set of the N-module model with extra target and obstacle modules.

    Parameters
    ----------
    weights : array_like, shape (N,)
        True weights on the simplex, N >= 3, in the order of the returned module names.
    n_steps : int, default 600
        Steps, in walks of 300 steps (one layout each; the last walk may be shorter).
    eta : float, default 30
        Inverse temperature.
    seed : int
        Seed of layouts, walks and actions.
    qtables : QTables, optional
        Unit Q-tables of the default world.

    Returns
    -------
    F : numpy.ndarray, shape (T, N, A)
    actions : numpy.ndarray of int, shape (T,)
    modules : tuple of str, length N
    """
    q = qtables or load_qtables()
    cfg = q.config
    w = np.asarray(weights, float)
    n = w.size
    if n < 3 or not np.isclose(w.sum(), 1.0) or np.any(w < 0):
        raise ValueError(f"weights must be N >= 3 non-negative numbers summing to 1, got {w}")
    rng = np.random.default_rng(seed)
    n_walks = -(-n_steps // 300)
    layouts = [sample_layout(cfg, rng) for _ in range(n_walks)]
    walker_w = w[:3] / w[:3].sum() if w[:3].sum() > 0 else np.full(3, 1 / 3)
    ep = simulate(layouts, walker_w, eta, q, 300, rng)
    states = [ep.states[..., i] for i in range(3)]
    for name in _module_names(n)[3:]:
        kind = name.split("-")[0]
        extra = [sample_layout(cfg, rng) for _ in range(n_walks)]
        objects = np.stack([lay.targets if kind == "target" else lay.obstacles for lay in extra])
        states.append(_object_states(ep.xy, ep.heading, objects, kind == "target", cfg))
    tables = np.concatenate([q.values, q.values[[0, 1] * n][: n - 3]]) if n > 3 else q.values
    state = np.stack(states, axis=-1).reshape(-1, n)[:n_steps]  # (T, N)
    F = tables[np.arange(n), state]  # (T, N, A)
    logits = eta * np.einsum("tna,n->ta", F, w)
    actions = np.argmax(logits + rng.gumbel(size=logits.shape), axis=1)
    return F, actions, _module_names(n)


def comparison_sizes(quick: bool) -> dict[str, Any]:
    """The sizes :func:`compare_samplers` runs at, small (``quick``) or full."""
    if quick:
        return {
            "n_modules": (3, 5),
            "deltas": (0.1, 0.05),
            "datasets": 1,
            "n_steps": 300,
            "gridwalk": {"draws": 500, "warmup": 200, "chains": 2},
            "nuts": {"draws": 200, "warmup": 200, "chains": 2},
        }
    return {
        "n_modules": (3, 5, 8),
        "deltas": (0.1, 0.05, 0.02, 0.01),
        "datasets": 3,
        "n_steps": 600,
        "gridwalk": {"draws": 5000, "warmup": 1000, "chains": 4},
        "nuts": {"draws": 1000, "warmup": 500, "chains": 4},
    }


def _posterior_numbers(dt) -> dict[str, float]:
    import arviz_stats

    post = dt["posterior"].dataset
    with np.errstate(invalid="ignore", divide="ignore"):  # a weight constant in every chain
        ess = arviz_stats.ess(dt, var_names=["w"], method="bulk").dataset["w"].values
        rhat = arviz_stats.rhat(dt, var_names=["w"]).dataset["w"].values
    ess, rhat = ess[np.isfinite(ess)], rhat[np.isfinite(rhat)]
    stats = dt["sample_stats"].dataset
    return {
        "mean": post["w"].mean(("chain", "draw")).values,
        "sd_mean": float(post["w"].std(("chain", "draw")).values.mean()),
        "ess_bulk_min": float(ess.min()) if ess.size else np.nan,
        "r_hat_max": float(rhat.max()) if rhat.size else np.nan,
        "acceptance": float(stats["acceptance_rate"].mean()),
        "divergences": int(stats["diverging"].sum()) if "diverging" in stats else 0,
    }


_COLUMNS = (
    "n_modules", "dataset", "sampler", "proposal", "delta", "grid_points", "cached",
    "draws_total", "seconds", "first_call_seconds", "sd_mean", "ess_bulk_min", "r_hat_max",
    "acceptance", "divergences", "ess_per_second", "rms_truth", "rms_vs_nuts",
    "rms_vs_exact", "grid_bias",
)  # fmt: skip
"""The columns of :func:`compare_samplers`' table, in order."""


def _comparison_row(
    dt: Any, seconds: float, first_call: float, settings: dict[str, int], w: np.ndarray
) -> dict[str, Any]:
    """A run's numbers (its posterior mean under ``mean``), the grid's left NaN."""
    numbers = _posterior_numbers(dt)
    mean = numbers["mean"]
    return {
        **numbers,
        "grid_points": np.nan,
        "cached": False,
        "draws_total": settings["chains"] * settings["draws"],
        "seconds": seconds,
        "first_call_seconds": first_call,
        "ess_per_second": numbers["ess_bulk_min"] / seconds,
        "rms_truth": float(np.sqrt(np.mean((mean - w) ** 2))),
        "rms_vs_nuts": np.nan,
        "rms_vs_exact": np.nan,
        "grid_bias": np.nan,
    }


def compare_samplers(
    n_modules: Sequence[int] = (3, 5, 8),
    deltas: Sequence[float] = (0.1, 0.05, 0.02, 0.01),
    *,
    datasets: int = 3,
    n_steps: int = 600,
    eta: float = 30.0,
    gridwalk: dict[str, int] | None = None,
    nuts: dict[str, int] | None = None,
    proposals: Sequence[str] = ("neighbour", "uniform"),
    seed: int = 0,
    qtables: QTables | None = None,
    progress: bool = True,
) -> pd.DataFrame:
    """Fit the same data sets with NUTS and with Gridwalk at several grid steps.

    Parameters
    ----------
    n_modules : sequence of int
        Numbers of modules (>= 3; see the module docstring for the extra modules).
    deltas : sequence of float
        Grid steps of Gridwalk.
    datasets : int
        Data sets per number of modules.
    n_steps : int
        Steps per data set.
    eta : float
        The known inverse temperature (both samplers fix it).
    gridwalk, nuts : dict, optional
        ``draws``, ``warmup``, ``chains`` of each sampler (default: the full sizes of
        :func:`comparison_sizes`).
    proposals : sequence of str
        Gridwalk proposals to run.
    seed : int
        Seed of the data and the samplers.
    qtables : QTables, optional
        Unit Q-tables.
    progress : bool
        A progress bar over runs on stderr.

    Returns
    -------
    pandas.DataFrame
        One row per run: ``n_modules``, ``dataset``, ``sampler``, ``proposal``, ``delta``,
        ``grid_points``, ``cached``, ``draws_total``, ``seconds``, ``first_call_seconds``,
        ``ess_bulk_min``, ``ess_per_second``, ``r_hat_max``, ``acceptance``,
        ``divergences``, ``sd_mean``, ``rms_truth``, ``rms_vs_nuts``, ``rms_vs_exact``,
        ``grid_bias`` (NaN where not defined).
    """
    from tqdm.auto import tqdm

    from bayes_modirl.inference import grid_posterior, run_gridwalk, run_nuts
    from bayes_modirl.inference.gridwalk import gridwalk_arguments
    from bayes_modirl.inference.nuts import nuts_arguments

    full = comparison_sizes(False)
    gw_settings = {**full["gridwalk"], **(gridwalk or {})}
    nuts_settings = {**full["nuts"], **(nuts or {})}
    q = qtables or load_qtables()
    lean = {"log_likelihood": False, "posterior_predictive": False}
    rng = np.random.default_rng(seed)
    data = []
    for n in n_modules:
        for d in range(datasets):
            w = rng.dirichlet(np.full(n, 2.0))
            F, actions, modules = extra_module_data(
                w, n_steps=n_steps, eta=eta, seed=seed + 1000 * n + d, qtables=q
            )
            data.append((n, d, w, F, actions, modules))
    jobs = [("nuts", None, None)] + [("gridwalk", p, dl) for dl in deltas for p in proposals]
    bar = tqdm(
        total=len(data) * len(jobs), desc="sampler runs", disable=not progress, file=sys.stderr
    )
    rows: list[dict[str, Any]] = []
    first_calls: dict[tuple, float] = {}
    nuts_means: dict[tuple[int, int], np.ndarray] = {}
    for n, d, w, F, actions, modules in data:
        for sampler, proposal, delta in jobs:
            settings = nuts_settings if sampler == "nuts" else gw_settings
            options = {"eta": eta, "modules": modules, "seed": seed + d}
            if sampler == "nuts":
                run = partial(run_nuts, F, actions, **nuts_arguments(**options, **settings, **lean))
            else:
                grid = gridwalk_arguments(delta=delta, proposal=proposal, **settings, **lean)
                run = partial(run_gridwalk, F, actions, **options, **grid)
            key = (sampler, proposal, delta, n)
            if key not in first_calls:  # compile this configuration once, timed apart
                start = time.perf_counter()
                run()
                first_calls[key] = time.perf_counter() - start
            start = time.perf_counter()
            dt = run()
            seconds = time.perf_counter() - start
            row = _comparison_row(dt, seconds, first_calls[key], settings, w)
            row.update({"n_modules": n, "dataset": d, "sampler": sampler})
            row.update({"proposal": proposal or "", "delta": np.nan if delta is None else delta})
            mean = row.pop("mean")
            if sampler == "nuts":
                nuts_means[(n, d)] = mean
            else:
                points = math.comb(round(1 / delta) + n - 1, n - 1)
                row["grid_points"] = points
                row["cached"] = bool(dt.attrs.get("cache", 0))
                row["rms_vs_nuts"] = float(np.sqrt(np.mean((mean - nuts_means[(n, d)]) ** 2)))
                if points <= MAX_EXACT_POINTS:
                    exact = grid_posterior(F, actions, eta=eta, delta=delta).mean
                    row["rms_vs_exact"] = float(np.sqrt(np.mean((mean - exact) ** 2)))
                    row["grid_bias"] = float(np.sqrt(np.mean((exact - nuts_means[(n, d)]) ** 2)))
            rows.append({k: row[k] for k in _COLUMNS})
            bar.update()
    bar.close()
    return pd.DataFrame(rows)


def plot_sampler_comparison(table: pd.DataFrame, path=None) -> Figure:
    """Three panels from :func:`compare_samplers`: ESS per second against the grid size,
    RMS error against the truth by grid step, and Gridwalk's acceptance rate.

    Parameters
    ----------
    table : pandas.DataFrame
        The output of :func:`compare_samplers`.
    path : path, optional
        PNG destination.
    """
    from bayes_modirl.workflow.plots import save

    fig = Figure(figsize=(13, 4), layout="constrained")
    ax_ess, ax_err, ax_acc = fig.subplots(1, 3)
    colors = {n: f"C{i}" for i, n in enumerate(sorted(table["n_modules"].unique()))}
    gw = table[table["sampler"] == "gridwalk"]
    nuts = table[table["sampler"] == "nuts"]
    for (n, proposal), g in gw.groupby(["n_modules", "proposal"]):
        agg = (
            g.groupby("delta")
            .agg(
                points=("grid_points", "first"),
                ess=("ess_per_second", "median"),
                err=("rms_truth", "median"),
                acc=("acceptance", "median"),
            )
            .sort_values("points")
        )
        style = "-o" if proposal == "neighbour" else "--s"
        label = f"N = {n}, Gridwalk {proposal}"
        ax_ess.plot(agg["points"], agg["ess"], style, color=colors[n], label=label)
        ax_err.plot(agg.index, agg["err"], style, color=colors[n], label=label)
        ax_acc.plot(agg["points"], agg["acc"], style, color=colors[n], label=label)
    for n, g in nuts.groupby("n_modules"):
        ax_ess.axhline(g["ess_per_second"].median(), color=colors[n], lw=1, ls=":")
        ax_err.axhline(
            g["rms_truth"].median(), color=colors[n], lw=1, ls=":", label=f"N = {n}, NUTS"
        )
    ax_ess.set(
        xscale="log",
        yscale="log",
        xlabel="grid points C(1/δ+N−1, N−1)",
        ylabel="bulk ESS (min over w) per second",
        title="efficiency (dotted: NUTS)",
    )
    ax_err.set(
        xscale="log",
        xlabel="grid step δ",
        ylabel="RMS(posterior mean − truth)",
        title="accuracy (dotted: NUTS)",
    )
    ax_err.invert_xaxis()
    ax_acc.set(
        xscale="log",
        xlabel="grid points",
        ylabel="mean acceptance",
        title="Gridwalk acceptance",
        ylim=(0, 1),
    )
    for ax in (ax_ess, ax_err, ax_acc):
        ax.grid(alpha=0.3)
    ax_err.legend(fontsize=7, ncol=1)
    return save(fig, path)
