"""The paper's experiments (§6), reproduced: ``bayes-modirl reproduce FIG --out DIR``.

Each figure writes PNGs and CSVs of the numbers behind them, then a manifest
``<figure>.json`` (settings, files, wall time). A figure whose manifest is there with the
same settings and all its files present is complete and is skipped, unless ``force=True``;
every file is written atomically, so an interrupted run leaves no half-written output and
the next run resumes with the first incomplete figure. ``quick=True`` runs a small version
(for the test suite); the default is the paper's size. All runs are seeded.

================  ========================================================================
fig2              trajectories for three weight sets, with behaviour statistics
fig3              unit value functions; recovered scaled values; log-likelihood on the simplex
fig4              RMS error of the estimated weights over the simplex grid of step 0.1
                  (66 weight vectors x 100 layouts), for every estimator
fig5              trajectories from estimated and from perturbed weights
fig6              RMS trajectory deviation across the weight grid
fig7a             error against the number of state–action pairs
fig7b             error against state-estimation noise (area-weighted perturbation α)
fig7c/d           error against the number of targets / obstacles (10–100)
gridwalk-vs-nuts  Gridwalk against NUTS for 3, 5 and 8 modules and several grid steps
                  (:mod:`bayes_modirl.workflow.sampler_comparison`; not part of ``all``)
================  ========================================================================

Every fit of a sweep is batched: the data sets are simulated together (the walker is
vectorised over episodes) and fitted by one compiled, :func:`jax.vmap`-ed estimator
(:mod:`bayes_modirl.inference.batch`).
"""

from __future__ import annotations

import json
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from bayes_modirl._version import __version__
from bayes_modirl.errors import InputError
from bayes_modirl.workflow.files import atomic_write, staged_folder, write_json
from bayes_modirl.workflow.plots import plot_value_functions, save
from bayes_modirl.workflow.report import ternary_xy
from bayes_modirl.world.config import WorldConfig
from bayes_modirl.world.encoders import (
    heading_edges,
    object_distance_edges,
    split_state,
    walkway_distance_edges,
)
from bayes_modirl.world.layout import Layout, sample_layout
from bayes_modirl.world.qtables import QTables, load_qtables
from bayes_modirl.world.walker import Episodes, simulate

FIGURES = ("fig2", "fig3", "fig4", "fig5", "fig6", "fig7a", "fig7b", "fig7c", "fig7d")
"""The paper's figures, in order (``"all"``)."""
EXPERIMENTS = (*FIGURES, "gridwalk-vs-nuts")
"""Everything :func:`reproduce` can make."""
ETA = 30.0
PAPER_W = np.array([0.5, 0.3, 0.2])

#: Estimators of the Fig. 4 sweep. ``-eq14`` variants use the paper's factorised
#: likelihood (Eq. 14); the others the joint softmax that the walker follows.
SWEEP = ("paper-ml", "paper-rml", "paper-ml-eq14", "paper-rml-eq14", "mle", "gridwalk", "nuts")
#: Settings of the samplers in sweeps, full size and quick: fewer draws than a single fit
#: gets (posterior means of a 2-D posterior need few), the same for every data set.
SWEEP_SAMPLERS = {
    False: {
        "gridwalk": {"delta": 0.05, "chains": 2, "draws": 1000, "warmup": 250},
        "nuts": {"chains": 2, "draws": 200, "warmup": 200},
    },
    True: {
        "gridwalk": {"delta": 0.05, "chains": 2, "draws": 200, "warmup": 100},
        "nuts": {"chains": 2, "draws": 100, "warmup": 100},
    },
}
_WALKS_PER_CHUNK = 660


@dataclass(frozen=True)
class Run:
    """Settings shared by the experiments."""

    out: Path
    quick: bool
    seed: int
    qtables: QTables
    progress: bool
    client: Any = None

    def bar(self, iterable, desc: str, total: int | None = None):
        """A progress bar on stderr (off when not wanted)."""
        from tqdm.auto import tqdm

        return tqdm(iterable, desc=desc, total=total, disable=not self.progress, file=sys.stderr)


@dataclass(frozen=True)
class FigureRun:
    """What :func:`reproduce` did for one figure.

    Attributes
    ----------
    name : str
        The figure (one of :data:`EXPERIMENTS`).
    made : bool
        ``True`` if it was made now, ``False`` if its outputs were complete and it was
        skipped.
    seconds : float
        Wall time of the run that made the outputs (read from the manifest when skipped).
    files : tuple of str
        The output files, relative to the output folder (the manifest not included).
    """

    name: str
    made: bool
    seconds: float
    files: tuple[str, ...]


def simplex_weights(delta: float, n: int = 3) -> np.ndarray:
    """Every weight vector on the simplex grid of step ``delta``, shape (G, n)."""
    from bayes_modirl.inference import simplex_grid

    return np.asarray(simplex_grid(n, delta))


def features(qtables: QTables, states: np.ndarray) -> np.ndarray:
    """Feature tensors of many walks: states (B, T, N) → ``F`` of shape (B, T, N, A)."""
    states = np.asarray(states)
    F = qtables.features(states.reshape(-1, states.shape[-1]))
    return F.reshape(*states.shape, F.shape[-1])


def estimate_batch(
    F: np.ndarray,
    actions: np.ndarray,
    method: str,
    *,
    quick: bool = False,
    seed: int = 0,
    progress: bool | None = None,
):
    """Weights of many data sets by one estimator with η known (= :data:`ETA`).

    Parameters
    ----------
    F : numpy.ndarray, shape (B, T, N, A)
        Feature tensors.
    actions : numpy.ndarray of int, shape (B, T)
        Observed actions.
    method : str
        One of :data:`SWEEP`; ``gridwalk`` and ``nuts`` give posterior means with the
        settings of :data:`SWEEP_SAMPLERS`.
    quick : bool
        Quick sampler settings.
    seed : int
        First seed of the samplers (data set ``b`` gets ``seed + b``).
    progress : bool, optional
        Progress bar over data sets.

    Returns
    -------
    BatchEstimate
    """
    from bayes_modirl.inference.gridwalk import GridwalkSettings, run_gridwalk_batch
    from bayes_modirl.inference.mle import fit_mle_batch
    from bayes_modirl.inference.nuts_batch import run_nuts_batch
    from bayes_modirl.inference.nuts_core import NutsSettings
    from bayes_modirl.inference.paper_ml import fit_paper_ml_batch

    common = {"eta": ETA, "progress": progress}
    if method == "mle":
        return fit_mle_batch(F, actions, **common)
    if method.startswith("paper-"):
        base = method.removesuffix("-eq14")
        if base not in ("paper-ml", "paper-rml"):
            raise InputError(f"unknown estimator {method!r}")
        return fit_paper_ml_batch(
            F,
            actions,
            regularised=base == "paper-rml",
            factorised=method.endswith("-eq14"),
            **common,
        )
    settings = SWEEP_SAMPLERS[bool(quick)]
    if method == "gridwalk":
        sampler = GridwalkSettings(**settings["gridwalk"])
        return run_gridwalk_batch(F, actions, seed=seed, sampler=sampler, **common)
    if method == "nuts":
        sampler = NutsSettings(**settings["nuts"])
        return run_nuts_batch(F, actions, seed=seed, sampler=sampler, **common)
    raise InputError(f"unknown estimator {method!r} (expected one of {', '.join(SWEEP)})")


def _estimator(method: str) -> Callable[..., Any]:
    """The batched function behind ``estimate_batch(..., method)``."""
    from bayes_modirl.inference.gridwalk import run_gridwalk_batch
    from bayes_modirl.inference.mle import fit_mle_batch
    from bayes_modirl.inference.nuts_batch import run_nuts_batch
    from bayes_modirl.inference.paper_ml import fit_paper_ml_batch

    if method.startswith("paper-"):
        return fit_paper_ml_batch
    return {"mle": fit_mle_batch, "gridwalk": run_gridwalk_batch, "nuts": run_nuts_batch}[method]


def batch_units(method: str, n_data: int) -> list[np.ndarray]:
    """The data sets of each unit of work when ``method`` fits ``n_data`` data sets on a cluster.

    One unit is one compiled call of the batched estimator: a chunk of its default size
    (e.g. 1,024 data sets for the MLE, 32 for NUTS), the last chunk padded by repeating the
    last data set, exactly as the estimator chunks the whole batch in one process -- so
    every data set is fitted by the same compiled program on the same inputs, and the
    estimates are identical. A batch no larger than one chunk is one unpadded unit.

    Returns
    -------
    list of numpy.ndarray of int
        Per unit, the indices of its data sets, shape (chunk,) (or (n_data,)); padding
        repeats index ``n_data - 1``.
    """
    import inspect

    size = int(inspect.signature(_estimator(method)).parameters["chunk"].default)
    if n_data <= size:
        return [np.arange(n_data)]
    return [np.minimum(np.arange(a, a + size), n_data - 1) for a in range(0, n_data, size)]


def _batch_unit(
    qtables: QTables,
    states: np.ndarray,
    actions: np.ndarray,
    quick: bool,
    seed: int,
    method: str,
    index: np.ndarray,
) -> dict[str, Any]:
    """One unit of :func:`estimate_many` on a worker: the estimates of data sets ``index``."""
    est = estimate_batch(
        features(qtables, states[index]),
        actions[index],
        method,
        quick=quick,
        seed=seed + index,
        progress=False,
    )
    return {
        "w": est.w,
        "eta": est.eta,
        "converged": est.converged,
        "w_sd": est.w_sd,
        "details": est.details,
        "seconds": est.seconds,
        "method": est.method,
    }


def estimate_many(
    run: Run, states: np.ndarray, actions: np.ndarray, methods: Sequence[str], *, seed: int
) -> dict[str, Any]:
    """:func:`estimate_batch` for several estimators, here or on ``run.client``'s workers.

    Parameters
    ----------
    run : Run
        The experiment; with ``run.client``, the estimators' chunks of data sets
        (:func:`batch_units`) run on its workers, all estimators at once.
    states : numpy.ndarray of int, shape (B, T, N)
        Module states of the data sets (the workers make the features from them).
    actions : numpy.ndarray of int, shape (B, T)
        Observed actions.
    methods : sequence of str
        Estimators of :data:`SWEEP`.
    seed : int
        First seed of the samplers (data set ``b`` gets ``seed + b``, wherever it runs).

    Returns
    -------
    dict of str to BatchEstimate
        By estimator; on a cluster ``seconds`` is the sum of its units' wall times.
    """
    from bayes_modirl.inference.batch import BatchEstimate
    from bayes_modirl.workflow.cluster import map_units

    if run.client is None:
        F = features(run.qtables, states)
        return {
            m: estimate_batch(F, actions, m, quick=run.quick, seed=seed, progress=run.progress)
            for m in methods
        }
    n_data = len(states)
    units = {(m, k): (m, idx) for m in methods for k, idx in enumerate(batch_units(m, n_data))}
    parts = map_units(
        _batch_unit,
        units,
        shared=(run.qtables, np.asarray(states), np.asarray(actions), run.quick, seed),
        client=run.client,
        desc="sweep chunks",
        unit="chunk",
        progress=run.progress,
    )
    out = {}
    for m in methods:
        pieces = [(parts[key], np.unique(units[key][1]).size) for key in units if key[0] == m]

        def joined(get: Callable[[dict], Any], pieces=pieces) -> np.ndarray:
            return np.concatenate([np.asarray(get(p))[:k] for p, k in pieces])

        first = pieces[0][0]
        out[m] = BatchEstimate(
            method=first["method"],
            w=joined(lambda p: p["w"]),
            eta=joined(lambda p: p["eta"]),
            converged=joined(lambda p: p["converged"]),
            seconds=float(sum(p["seconds"] for p, _ in pieces)),
            w_sd=None if first["w_sd"] is None else joined(lambda p: p["w_sd"]),
            details={d: joined(lambda p, d=d: p["details"][d]) for d in first["details"]},
        )
    return out


def _concat_episodes(parts: Sequence[Episodes]) -> Episodes:
    """Episodes of several simulations, in order (objects padded to a common number)."""
    touched = {}
    for kind in parts[0].touched_at:
        k = max(p.touched_at[kind].shape[1] for p in parts)
        touched[kind] = np.concatenate(
            [
                np.pad(t, ((0, 0), (0, k - t.shape[1])), constant_values=-1)
                for t in (p.touched_at[kind] for p in parts)
            ]
        )
    contacts = {
        kind: np.concatenate([p.contacts[kind] for p in parts]) for kind in parts[0].contacts
    }
    fields = ("xy", "heading", "actions", "states", "on_walkway")
    joined = {f: np.concatenate([getattr(p, f) for p in parts]) for f in fields}
    return Episodes(touched_at=touched, contacts=contacts, **joined)


def walk_batch(
    run: Run,
    weights: np.ndarray,
    n_steps: int = 300,
    *,
    seed: int,
    config: WorldConfig | None = None,
    desc: str = "walks",
) -> tuple[Episodes, list[Layout]]:
    """One fresh layout per row of ``weights`` (B, N), walked ``n_steps`` at η = 30.

    The walks are simulated in chunks of episodes, with a progress bar when there are
    several chunks.
    """
    cfg = config or run.qtables.config
    rng = np.random.default_rng(seed)
    layouts = [sample_layout(cfg, rng) for _ in range(len(weights))]
    starts = range(0, len(weights), _WALKS_PER_CHUNK)
    bar = run.bar(starts, desc, total=len(starts)) if len(starts) > 1 else starts
    parts = [
        simulate(
            layouts[i : i + _WALKS_PER_CHUNK],
            weights[i : i + _WALKS_PER_CHUNK],
            ETA,
            run.qtables,
            n_steps,
            rng,
        )
        for i in bar
    ]
    return (parts[0] if len(parts) == 1 else _concat_episodes(parts)), layouts


def rms(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Root mean square difference over the last axis."""
    return np.sqrt(np.mean((np.asarray(a) - np.asarray(b)) ** 2, axis=-1))


def _random_weights(rng: np.random.Generator, size: int) -> np.ndarray:
    """Weights uniform on the simplex, shape (size, 3)."""
    return rng.dirichlet(np.ones(3), size=size)


def fig2(run: Run) -> list[str]:
    """Trajectories for (0.5, 0.3, 0.2), target only, obstacle only; behaviour statistics."""
    sets = {"mixed (0.5, 0.3, 0.2)": PAPER_W, "target only": [1, 0, 0], "obstacle only": [0, 1, 0]}
    n = 3 if run.quick else 40
    rng = np.random.default_rng(run.seed)
    layouts = [sample_layout(run.qtables.config, rng) for _ in range(n)]
    rows, fig = [], Figure(figsize=(11, 6.5), layout="constrained")
    axes = fig.subplots(len(sets), 1, sharex=True)
    for ax, (name, w) in zip(axes, sets.items(), strict=True):
        ep = simulate(layouts, np.asarray(w, float), ETA, run.qtables, 300, rng)
        rows.append(
            {
                "weights": name,
                "on_walkway": ep.on_walkway.mean(),
                "targets_touched": ep.targets_touched.mean(),
                "obstacle_contact_steps": ep.obstacle_contacts.mean(),
                "layouts": n,
            }
        )
        lay = layouts[0]
        ax.axhspan(-lay.walkway.width / 2, lay.walkway.width / 2, color="#dddddd", zorder=0)
        ax.scatter(*lay.targets.T, s=18, color="#e377c2")
        ax.scatter(*lay.obstacles.T, s=18, color="#1f77b4")
        for b in range(min(n, 5)):
            if layouts[b] is lay:
                ax.plot(*ep.xy[b].T, color="k", lw=1)
        # more walks of the same weights in the same layout show the variability
        again = simulate([lay] * 5, np.asarray(w, float), ETA, run.qtables, 300, rng)
        for b in range(5):
            ax.plot(*again.xy[b].T, color="k", lw=0.6, alpha=0.5)
        ax.set_title(
            f"{name}: on walkway {rows[-1]['on_walkway']:.2f}, targets "
            f"{rows[-1]['targets_touched']:.1f}, obstacle contacts "
            f"{rows[-1]['obstacle_contact_steps']:.1f} per 300 steps",
            fontsize=9,
        )
        ax.set_aspect("equal", adjustable="datalim")
    axes[-1].set_xlabel("x (m)")
    return _write(run, "fig2", fig, pd.DataFrame(rows))


# --------------------------------------------------------------------------------------
# Fig. 3


def fig3(run: Run) -> list[str]:
    """(a) unit value functions, (b) scaled by the estimated weights, (c) log-likelihood."""
    import jax

    from bayes_modirl.inference import fit_mle, log_likelihood

    ep, _ = walk_batch(run, PAPER_W[None], 300, seed=run.seed)
    F = run.qtables.features(ep.states[0])
    est = fit_mle(F, ep.actions[0], eta=ETA)
    V = run.qtables.state_values()
    fig_a = plot_value_functions(run.qtables)
    fig_b = plot_value_functions(run.qtables, values=est.w[:, None] * V)
    fig_b.suptitle(f"scaled value functions w·V₁, w = {np.round(est.w, 2).tolist()}")
    grid = simplex_weights(0.1 if run.quick else 0.02)
    surface = jax.jit(jax.vmap(log_likelihood, in_axes=(None, None, 0, None)))
    ll = np.asarray(surface(F, ep.actions[0], grid, ETA), dtype=float)
    fig_c = Figure(figsize=(6, 5.2), layout="constrained")
    ax = fig_c.subplots()
    p = ternary_xy(grid)
    tc = ax.tricontourf(p[:, 0], p[:, 1], ll - ll.max(), levels=30)
    fig_c.colorbar(tc, ax=ax, label="log-likelihood − max")
    t = ternary_xy(PAPER_W)
    ax.plot(*t, "*", color="w", mec="k", ms=14, label="truth")
    e = ternary_xy(est.w)
    ax.plot(*e, "o", color="r", mec="k", ms=7, label="MLE")
    ax.legend()
    ax.set_aspect("equal")
    ax.axis("off")
    ax.set_title(
        "log-likelihood on the simplex\n(top: target, left: obstacle, right: walkway)", fontsize=10
    )
    table = pd.DataFrame(grid, columns=list(run.qtables.modules)).assign(log_likelihood=ll)
    return _write(run, "fig3", {"a": fig_a, "b": fig_b, "c": fig_c}, table)


# --------------------------------------------------------------------------------------
# Fig. 4


def _ternary_panel(ax, grid: np.ndarray, values: np.ndarray, title: str, vmax: float, size: float):
    """Hexagons at the grid's weight vectors, coloured by ``values`` (G,)."""
    p = ternary_xy(grid)
    sc = ax.scatter(
        p[:, 0], p[:, 1], c=values, s=size, cmap="viridis", vmin=0, vmax=vmax, marker="h"
    )
    ax.set_title(title, fontsize=9)
    ax.set_aspect("equal")
    ax.axis("off")
    return sc


def sweep_summary(per_grid: pd.DataFrame) -> pd.DataFrame:
    """Figures of a Fig. 4 sweep per estimator, from the mean RMS at each grid point.

    Parameters
    ----------
    per_grid : pandas.DataFrame
        One row per (grid point, estimator): ``estimator``, ``w_target``, ``w_obstacle``,
        ``w_walkway``, ``rms`` (mean over layouts).

    Returns
    -------
    pandas.DataFrame
        Per estimator: mean, median and largest RMS over the grid, the share of grid
        points with RMS at most 0.1, 0.15 and 0.3, and the largest RMS where the target
        or the obstacle weight is 0 (the paper's "two of the three tasks").
    """
    rows = []
    for m, g in per_grid.groupby("estimator", sort=False):
        r = g["rms"]
        two_tasks = (g["w_target"] == 0) | (g["w_obstacle"] == 0)
        rows.append(
            {
                "estimator": m,
                "mean_rms": r.mean(),
                "median_rms": r.median(),
                "max_rms": r.max(),
                "share_le_0.1": (r <= 0.1).mean(),
                "share_le_0.15": (r <= 0.15).mean(),
                "share_le_0.3": (r <= 0.3).mean(),
                "max_rms_two_tasks": r[two_tasks].max(),
            }
        )
    return pd.DataFrame(rows)


def fig4(run: Run) -> list[str]:
    """RMS error of the estimated weights across the simplex grid (step 0.1), per estimator.

    Writes ``fig4.csv`` (one row per data set and estimator: truth, estimate, RMS),
    ``fig4_grid.csv`` (mean RMS per grid point), ``fig4_summary.csv`` (see
    :func:`sweep_summary`) and ``fig4_timings.csv`` (wall time of the simulation and of
    each estimator over all data sets, compilation included).
    """
    grid = simplex_weights(0.5 if run.quick else 0.1)
    n_rep = 2 if run.quick else 100
    weights = np.repeat(grid, n_rep, axis=0)
    start = time.perf_counter()
    ep, _ = walk_batch(run, weights, 300, seed=run.seed, desc="fig4 walks")
    n_data = len(ep.states)
    timings = [{"stage": "simulate", "datasets": n_data, "seconds": time.perf_counter() - start}]
    frames = []
    modules = run.qtables.modules
    estimates = estimate_many(run, ep.states, ep.actions, SWEEP, seed=run.seed)
    for m, est in estimates.items():
        timings.append({"stage": m, "datasets": len(est), "seconds": est.seconds})
        frame = pd.DataFrame(
            {
                "grid": np.repeat(np.arange(len(grid)), n_rep),
                "layout": np.tile(np.arange(n_rep), len(grid)),
                "estimator": m,
                **{f"w_{k}": weights[:, i] for i, k in enumerate(modules)},
                **{f"est_{k}": est.w[:, i] for i, k in enumerate(modules)},
                "rms": rms(est.w, weights),
                "converged": est.converged,
            }
        )
        frames.append(frame)
    df = pd.concat(frames, ignore_index=True)
    timings.append(
        {
            "stage": "simulate + mle",
            "datasets": n_data,
            "seconds": timings[0]["seconds"] + timings[1 + SWEEP.index("mle")]["seconds"],
        }
    )
    keys = ["grid", "estimator", *(f"w_{k}" for k in modules)]
    per_grid = df.groupby(keys, sort=False)["rms"].mean().reset_index()
    fig = Figure(figsize=(14, 7.4), layout="constrained")
    axes = fig.subplots(2, 4).ravel()
    vmax = float(per_grid["rms"].max())
    for ax, m in zip(axes, SWEEP, strict=False):
        g = per_grid[per_grid["estimator"] == m]
        sc = _ternary_panel(
            ax,
            grid,
            g["rms"].to_numpy(),
            f"{m}: mean RMS {g['rms'].mean():.3f}, max {g['rms'].max():.3f}",
            vmax,
            140 if run.quick else 110,
        )
    for ax in axes[len(SWEEP) :]:
        ax.axis("off")
    fig.colorbar(sc, ax=axes, label=f"RMS error of w (mean over {n_rep} layouts)")
    fig.suptitle("RMS error across true weights (top: target, left: obstacle, right: walkway)")
    return _write(
        run,
        "fig4",
        fig,
        {
            "": df,
            "_grid": per_grid,
            "_summary": sweep_summary(per_grid),
            "_timings": pd.DataFrame(timings),
        },
    )


# --------------------------------------------------------------------------------------
# Fig. 5 and 6


def _trajectory_rms(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """RMS distance (m) between walks of equal length, shape (...)."""
    return np.sqrt(np.mean(np.sum((a - b) ** 2, axis=-1), axis=-1))


def fig5(run: Run) -> list[str]:
    """The original walk, ten walks from estimated weights, and from perturbed weights."""
    from bayes_modirl.inference import fit_mle

    cases = {
        "(0.5, 0.3, 0.2)": PAPER_W,
        "(0.55, 0, 0.45)": [0.55, 0, 0.45],
        "(0, 0.55, 0.45)": [0, 0.55, 0.45],
    }
    rng = np.random.default_rng(run.seed)
    fig = Figure(figsize=(11, 2.2 * (len(cases) + 3)), layout="constrained")
    axes = fig.subplots(len(cases) + 3, 1, sharex=True)
    rows = []
    k = 3 if run.quick else 10
    for j, (name, w) in enumerate(cases.items()):
        w = np.asarray(w, float)
        ep, lays = walk_batch(run, w[None], 300, seed=run.seed + j)
        est = fit_mle(run.qtables.features(ep.states[0]), ep.actions[0], eta=ETA).w
        start = {
            "start_xy": np.repeat(ep.xy[:, 0], k, 0),
            "start_heading": np.repeat(ep.heading[:, 0], k),
        }
        again = simulate(lays * k, est, ETA, run.qtables, 300, rng, **start)
        ax = axes[j]
        _draw_layout(ax, lays[0])
        for b in range(k):
            ax.plot(*again.xy[b].T, color="tab:orange", lw=0.7, alpha=0.6)
        ax.plot(*ep.xy[0].T, color="k", lw=1.5)
        ax.set_title(
            f"w = {name}; estimated {np.round(est, 2).tolist()}: original (black), "
            f"{k} walks from the estimate (orange)",
            fontsize=9,
        )
        rows.append(
            {
                "case": name,
                "kind": "estimated",
                "noise": 0.0,
                "rms_m": float(_trajectory_rms(again.xy, ep.xy[0]).mean()),
            }
        )
        if j == 0:
            for i, noise in enumerate((0.05, 0.10, 0.20)):
                pert = w * (1 + rng.uniform(-noise, noise, size=(k, 3)))
                pert /= pert.sum(axis=1, keepdims=True)
                moved = simulate(lays * k, pert, ETA, run.qtables, 300, rng, **start)
                ax = axes[len(cases) + i]
                _draw_layout(ax, lays[0])
                for b in range(k):
                    ax.plot(*moved.xy[b].T, color="tab:green", lw=0.7, alpha=0.6)
                ax.plot(*ep.xy[0].T, color="k", lw=1.5)
                ax.set_title(
                    f"w = {name} perturbed by {noise:.0%} uniform noise (green)", fontsize=9
                )
                rows.append(
                    {
                        "case": name,
                        "kind": "perturbed",
                        "noise": noise,
                        "rms_m": float(_trajectory_rms(moved.xy, ep.xy[0]).mean()),
                    }
                )
    axes[-1].set_xlabel("x (m)")
    return _write(run, "fig5", fig, pd.DataFrame(rows))


def _draw_layout(ax, lay) -> None:
    pts = lay.walkway.points
    ax.fill_between(
        pts[:, 0],
        pts[:, 1] - lay.walkway.width / 2,
        pts[:, 1] + lay.walkway.width / 2,
        color="#dddddd",
        lw=0,
        zorder=0,
    )
    ax.scatter(*lay.targets.T, s=14, color="#e377c2")
    ax.scatter(*lay.obstacles.T, s=14, color="#1f77b4")
    ax.set_aspect("equal", adjustable="datalim")


def fig6(run: Run) -> list[str]:
    """Across the weight grid: RMS deviation between walks with the same weights (a) and
    between the demonstrator's walk and walks from the estimated weights (b)."""
    from bayes_modirl.inference.mle import fit_mle_batch

    grid = simplex_weights(0.5 if run.quick else 0.1)
    k = 3 if run.quick else 100
    ep, lays = walk_batch(run, grid, 300, seed=run.seed)
    est = fit_mle_batch(features(run.qtables, ep.states), ep.actions, eta=ETA).w
    rng = np.random.default_rng(run.seed + 1)
    start = {
        "start_xy": np.repeat(ep.xy[:, 0], k, 0),
        "start_heading": np.repeat(ep.heading[:, 0], k),
    }
    demo = np.repeat(ep.xy, k, axis=0)
    repeated = [lay for lay in lays for _ in range(k)]
    deviation = {}
    for name, w in (("same_weights_rms_m", grid), ("estimated_weights_rms_m", est)):
        again = simulate(repeated, np.repeat(w, k, axis=0), ETA, run.qtables, 300, rng, **start)
        deviation[name] = _trajectory_rms(again.xy, demo).reshape(len(grid), k).mean(axis=1)
    df = pd.DataFrame(
        {
            "grid": np.arange(len(grid)),
            **{f"w_{m}": grid[:, i] for i, m in enumerate(run.qtables.modules)},
            **{f"est_{m}": est[:, i] for i, m in enumerate(run.qtables.modules)},
            **deviation,
        }
    )
    fig = Figure(figsize=(8, 3.8), layout="constrained")
    axes = fig.subplots(1, 2)
    vmax = max(float(v.max()) for v in deviation.values())
    for ax, col, title in zip(
        axes,
        ["same_weights_rms_m", "estimated_weights_rms_m"],
        ["(a) same weights", "(b) estimated weights"],
        strict=True,
    ):
        sc = _ternary_panel(ax, grid, df[col].to_numpy(), title, vmax, 90)
    fig.colorbar(sc, ax=axes, label="RMS deviation from the demonstrator's walk (m)")
    return _write(run, "fig6", fig, df)


# --------------------------------------------------------------------------------------
# Fig. 7


def perturb_states(
    states: np.ndarray, alpha: float, cfg: WorldConfig, rng: np.random.Generator
) -> np.ndarray:
    """Move states to an adjacent bin with probability α × (bin area / largest bin area).

    The paper's state-estimation noise (§6): states far from an object (large bins) change
    more often than near ones. A change moves the distance or the heading bin by ±1 (kept in
    range), chosen at random.

    Parameters
    ----------
    states
        Module states, shape (T, N) in module order.
    alpha
        Perturbation probability of the largest bin, in [0, 1].
    cfg
        World configuration.
    rng
        Random generator.
    """
    out = states.copy()
    h = heading_edges(cfg)
    width_h = h[:, 1] - h[:, 0]
    for n, m in enumerate(cfg.modules):
        if m.needs_walkway:
            e = walkway_distance_edges(cfg)
            area_d = e[:, 1] - e[:, 0]
        else:
            e = object_distance_edges(cfg)
            area_d = (e[:, 1] ** 2 - e[:, 0] ** 2) / 2
        area = area_d[:, None] * width_h[None, :]
        p = alpha * area / area.max()
        d, hb = split_state(states[:, n], cfg)
        change = rng.uniform(size=len(d)) < p[d, hb]
        step = rng.choice([-1, 1], size=len(d))
        along_d = rng.uniform(size=len(d)) < 0.5
        d2 = np.where(change & along_d, np.clip(d + step, 0, area.shape[0] - 1), d)
        h2 = np.where(change & ~along_d, np.clip(hb + step, 0, area.shape[1] - 1), hb)
        out[:, n] = d2 * cfg.n_heading_bins + h2
    return out


#: Estimators of the Fig. 7 curves: the package's default and the paper's Eq. 24, on the
#: joint likelihood and on the paper's factorised Eq. 14.
CURVE_ESTIMATORS = ("mle", "paper-rml", "paper-rml-eq14")


def _error_curve(
    run: Run,
    name: str,
    values: Sequence[float],
    data: Callable[[float], tuple[np.ndarray, np.ndarray, np.ndarray]],
    xlabel: str,
    log_x: bool = False,
) -> list[str]:
    """Mean ± sd of the RMS error over the data sets made for each value.

    ``data(v)`` returns the feature tensors (R, T, N, A), actions (R, T) and true weights
    (R, N) of the R data sets for the value ``v``; each estimator of
    :data:`CURVE_ESTIMATORS` fits them as one batch.
    """
    frames = []
    for v in run.bar(values, f"{name} values"):
        F, actions, w_true = data(v)
        for m in CURVE_ESTIMATORS:
            est = estimate_batch(F, actions, m, quick=run.quick, progress=False)
            frames.append(
                pd.DataFrame(
                    {
                        "value": v,
                        "rep": np.arange(len(F)),
                        "estimator": m,
                        "rms": rms(est.w, w_true),
                        "converged": est.converged,
                    }
                )
            )
    df = pd.concat(frames, ignore_index=True)
    fig = Figure(figsize=(5.4, 3.8), layout="constrained")
    ax = fig.subplots()
    labels = {
        "mle": "constrained MLE (default)",
        "paper-rml": "Eq. 24, joint likelihood",
        "paper-rml-eq14": "Eq. 24 on Eq. 14 (the paper's)",
    }
    for i, (m, g) in enumerate(df.groupby("estimator", sort=False)):
        agg = g.groupby("value")["rms"].agg(["mean", "std"])
        x = agg.index.to_numpy(float)  # the estimators side by side
        x = x * 1.03 ** (i - 1) if log_x else x + (i - 1) * 0.01 * (max(values) - min(values))
        ax.errorbar(
            x,
            agg["mean"],
            yerr=agg["std"],
            marker="o",
            capsize=3,
            label=labels.get(m, m),
        )
    ax.set_xlabel(xlabel)
    if log_x:
        ax.set_xscale("log")
    ax.set_ylabel("RMS error of w (η known), mean ± sd")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _write(run, name, fig, df)


def _reps(run: Run) -> int:
    return 4 if run.quick else 100


def fig7a(run: Run) -> list[str]:
    """Error against the number of state–action pairs (300 = one 40 m walk).

    As in the paper, each of the 100 data sets has its own random weights; data beyond 300
    pairs come from further 300-step walks in new layouts (one layout per walk, as in the
    paper's protocol), and a data set of ``v`` pairs is the first ``v`` of them.
    """
    values = [50, 300] if run.quick else [25, 50, 100, 200, 300, 600, 1200, 2400]
    reps, per_walk = _reps(run), 300
    n_walks = -(-max(values) // per_walk)
    w_true = _random_weights(np.random.default_rng(run.seed), reps)
    ep, _ = walk_batch(run, np.repeat(w_true, n_walks, axis=0), per_walk, seed=run.seed)
    states = ep.states.reshape(reps, n_walks * per_walk, -1)
    actions = ep.actions.reshape(reps, n_walks * per_walk)

    def data(v: float):
        T = int(v)
        return features(run.qtables, states[:, :T]), actions[:, :T], w_true

    return _error_curve(run, "fig7a", values, data, "state–action pairs", log_x=True)


def fig7b(run: Run) -> list[str]:
    """Error against the state-estimation noise α (area-weighted perturbation)."""
    values = [0.0, 0.5] if run.quick else [0.0, 0.1, 0.25, 0.5, 0.75, 1.0]
    reps = _reps(run)
    cfg = run.qtables.config
    w_true = _random_weights(np.random.default_rng(run.seed), reps)
    ep, _ = walk_batch(run, w_true, 300, seed=run.seed)
    flat = ep.states.reshape(-1, ep.states.shape[-1])

    def data(v: float):
        noise = np.random.default_rng([run.seed, round(1000 * v)])
        noisy = perturb_states(flat, v, cfg, noise).reshape(ep.states.shape)
        return features(run.qtables, noisy), ep.actions, w_true

    return _error_curve(run, "fig7b", values, data, "perturbation probability α")


def _objects_curve(run: Run, name: str, field_: str) -> list[str]:
    values = [10, 50] if run.quick else [10, 20, 30, 40, 50, 60, 70, 80, 90, 100]
    reps = _reps(run)

    def data(v: float):
        w_true = _random_weights(np.random.default_rng([run.seed, int(v)]), reps)
        cfg = run.qtables.config.with_counts(**{field_: int(v)})
        ep, _ = walk_batch(run, w_true, 300, seed=run.seed + int(v), config=cfg)
        return features(run.qtables, ep.states), ep.actions, w_true

    label = f"{field_}s"
    return _error_curve(run, name, values, data, f"number of {label} along the walkway")


def fig7c(run: Run) -> list[str]:
    """Error against the number of targets."""
    return _objects_curve(run, "fig7c", "target")


def fig7d(run: Run) -> list[str]:
    """Error against the number of obstacles."""
    return _objects_curve(run, "fig7d", "obstacle")


def gridwalk_vs_nuts(run: Run) -> list[str]:
    """Gridwalk against NUTS on the same data (:mod:`~.sampler_comparison`)."""
    from bayes_modirl.workflow.sampler_comparison import (
        compare_samplers,
        comparison_sizes,
        plot_sampler_comparison,
    )

    table = compare_samplers(
        **comparison_sizes(run.quick), seed=run.seed, qtables=run.qtables, progress=run.progress
    )
    return _write(run, "gridwalk-vs-nuts", plot_sampler_comparison(table), table)


# --------------------------------------------------------------------------------------
# Output, resumption


def _write(
    run: Run,
    name: str,
    figs: Figure | dict[str, Figure],
    tables: pd.DataFrame | dict[str, pd.DataFrame],
) -> list[str]:
    """Stage the PNGs and CSVs of one figure and move them into ``run.out`` together.

    ``figs`` and ``tables`` map a suffix to an item (``{"a": fig}`` writes
    ``<name>a.png``; ``{"_grid": table}`` writes ``<name>_grid.csv``). Returns the file
    names.
    """
    figs = {"": figs} if isinstance(figs, Figure) else figs
    tables = {"": tables} if isinstance(tables, pd.DataFrame) else tables
    names = []
    with staged_folder(run.out) as stage:
        for suffix, f in figs.items():
            names.append(f"{name}{suffix}.png")
            save(f, stage / names[-1])
        for suffix, table in tables.items():
            names.append(f"{name}{suffix}.csv")
            atomic_write(stage / names[-1], lambda p, t=table: t.to_csv(p, index=False))
    return names


def _manifest(out: Path, name: str) -> Path:
    return out / f"{name}.json"


def _complete(out: Path, name: str, quick: bool, seed: int) -> dict[str, Any] | None:
    """The manifest of a complete earlier run with the same settings, else ``None``."""
    try:
        manifest = json.loads(_manifest(out, name).read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(manifest, dict) or manifest.get("settings") != {"quick": quick, "seed": seed}:
        return None
    files = manifest.get("files")
    if not isinstance(files, list) or not all((out / str(f)).is_file() for f in files):
        return None
    return manifest


_MAKERS: dict[str, Callable[[Run], list[str]]] = {}


def reproduce(
    figures: Sequence[str] | str,
    out: Path | str,
    *,
    quick: bool = False,
    seed: int = 0,
    qtables: QTables | None = None,
    progress: bool = True,
    force: bool = False,
    client: Any = None,
) -> list[FigureRun]:
    """Reproduce figures of the paper into ``out`` (``"all"`` for every figure of §6).

    Parameters
    ----------
    figures : str or sequence of str
        Names from :data:`EXPERIMENTS`, or ``"all"`` (:data:`FIGURES`).
    out : path
        Output folder (created if needed).
    quick : bool, default False
        Small sizes (for tests); the default is the paper's size.
    seed : int, default 0
        Seed of every random draw.
    qtables : QTables, optional
        Unit Q-tables (default: :func:`~bayes_modirl.world.qtables.load_qtables`).
    progress : bool, default True
        Progress bars on stderr.
    force : bool, default False
        Make figures again even when their outputs in ``out`` are complete.
    client : distributed.Client, optional
        Fit the batches of the Fig. 4 sweep on the workers of this Dask client, chunk by
        chunk (:func:`estimate_many`; :mod:`bayes_modirl.workflow.cluster`), with the
        numbers of a run in this process. Default: everything in this process.

    Returns
    -------
    list of FigureRun
        One per figure, in order, saying whether it was made or skipped and its wall time.
    """
    names = (
        list(FIGURES)
        if figures == "all" or figures == ["all"]
        else list([figures] if isinstance(figures, str) else figures)
    )
    unknown = [f for f in names if f not in EXPERIMENTS]
    if unknown:
        raise InputError(
            f"unknown figure {unknown[0]!r} (expected one of {', '.join(EXPERIMENTS)}, all)"
        )
    out = Path(out)
    run = Run(out, quick, seed, qtables or load_qtables(), progress, client)
    done = []
    for name in names:
        previous = None if force else _complete(out, name, quick, seed)
        if previous is not None:
            done.append(
                FigureRun(name, False, float(previous["seconds"]), tuple(previous["files"]))
            )
            continue
        _manifest(out, name).unlink(missing_ok=True)  # incomplete until the new one is written
        start = time.perf_counter()
        files = _MAKERS[name](run)
        seconds = time.perf_counter() - start
        write_json(
            _manifest(out, name),
            {
                "figure": name,
                "settings": {"quick": quick, "seed": seed},
                "files": files,
                "seconds": round(seconds, 3),
                "bayes_modirl_version": __version__,
                "finished": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
            },
        )
        done.append(FigureRun(name, True, seconds, tuple(files)))
    return done


_MAKERS.update({name: globals()[name] for name in FIGURES})
_MAKERS["gridwalk-vs-nuts"] = gridwalk_vs_nuts
