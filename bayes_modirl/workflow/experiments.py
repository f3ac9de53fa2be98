"""The paper's experiments (§6), reproduced: ``bayes-modirl reproduce FIG --out DIR``.

Each figure writes PNGs and a CSV of the numbers behind them. ``quick=True`` runs a small
version (for the test suite); the default is the paper's size. All runs are seeded.

========  ==========================================================================
fig2      trajectories for three weight sets, with behaviour statistics
fig3      unit value functions; recovered scaled values; log-likelihood on the simplex
fig4      RMS error of the estimated weights over the simplex grid of step 0.1
fig5      trajectories from estimated and from perturbed weights
fig6      RMS trajectory deviation across the weight grid
fig7a     error against the number of state–action pairs
fig7b     error against state-estimation noise (area-weighted perturbation α)
fig7c/d   error against the number of targets / obstacles (10–100)
========  ==========================================================================
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from bayes_modirl.errors import InputError
from bayes_modirl.workflow.files import atomic_write, staged_folder
from bayes_modirl.workflow.plots import plot_value_functions, save
from bayes_modirl.workflow.report import ternary_xy
from bayes_modirl.world.config import WorldConfig
from bayes_modirl.world.encoders import (
    heading_edges,
    object_distance_edges,
    split_state,
    walkway_distance_edges,
)
from bayes_modirl.world.layout import sample_layout
from bayes_modirl.world.qtables import QTables, load_qtables
from bayes_modirl.world.walker import Episodes, simulate

FIGURES = ("fig2", "fig3", "fig4", "fig5", "fig6", "fig7a", "fig7b", "fig7c", "fig7d")
ETA = 30.0
PAPER_W = np.array([0.5, 0.3, 0.2])
#: Estimators of the Fig. 4 sweep, with how many layouts each gets per weight vector at
#: full size (NUTS is the costly one).
SWEEP_ESTIMATORS = {"paper-ml": 100, "paper-rml": 100, "mle": 100, "gridwalk": 100, "nuts": 10}


@dataclass(frozen=True)
class Run:
    """Settings shared by the experiments."""

    out: Path
    quick: bool
    seed: int
    qtables: QTables
    progress: bool

    def bar(self, iterable, desc: str, total: int | None = None):
        """A progress bar on stderr (off when not wanted)."""
        from tqdm.auto import tqdm

        return tqdm(iterable, desc=desc, total=total, disable=not self.progress, file=sys.stderr)


def simplex_weights(delta: float, n: int = 3) -> np.ndarray:
    """Every weight vector on the simplex grid of step ``delta``, shape (G, n)."""
    from bayes_modirl.inference import simplex_grid

    return np.asarray(simplex_grid(n, delta))


def estimate(F: np.ndarray, actions: np.ndarray, method: str, seed: int = 0) -> np.ndarray:
    """Weights estimated by one method with η known (= :data:`ETA`), shape (N,).

    ``nuts`` and ``gridwalk`` give posterior means (2 chains; no predictive groups).
    """
    from bayes_modirl.inference import fit_mle, fit_paper_ml, run_gridwalk, run_nuts

    if method == "mle":
        return fit_mle(F, actions, eta=ETA).w
    if method in ("paper-ml", "paper-rml"):
        return fit_paper_ml(F, actions, eta=ETA, regularised=method == "paper-rml").w
    lean = {"log_likelihood": False, "posterior_predictive": False, "chains": 2, "seed": seed}
    if method == "nuts":
        dt = run_nuts(F, actions, eta=ETA, draws=300, warmup=300, **lean)
    elif method == "gridwalk":
        dt = run_gridwalk(F, actions, eta=ETA, delta=0.05, draws=2000, warmup=500, **lean)
    else:
        raise InputError(f"unknown estimator {method!r}")
    return dt["posterior"]["w"].mean(("chain", "draw")).values


def walk(
    run: Run,
    weights: np.ndarray,
    n_steps: int = 300,
    *,
    seed: int,
    config: WorldConfig | None = None,
) -> tuple[Episodes, list]:
    """One fresh layout per weight vector (rows of ``weights``), walked at η = 30."""
    cfg = config or run.qtables.config
    rng = np.random.default_rng(seed)
    layouts = [sample_layout(cfg, rng) for _ in range(len(weights))]
    return simulate(layouts, weights, ETA, run.qtables, n_steps, rng), layouts


def rms(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Root mean square difference over the last axis."""
    return np.sqrt(np.mean((np.asarray(a) - np.asarray(b)) ** 2, axis=-1))


# --------------------------------------------------------------------------------------
# Fig. 2


def fig2(run: Run) -> None:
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
    _write(run, "fig2", fig, pd.DataFrame(rows))


# --------------------------------------------------------------------------------------
# Fig. 3


def fig3(run: Run) -> None:
    """(a) unit value functions, (b) scaled by the estimated weights, (c) log-likelihood."""
    from bayes_modirl.inference import fit_mle, log_likelihood

    ep, _ = walk(run, PAPER_W[None], 300, seed=run.seed)
    F = run.qtables.features(ep.states[0])
    est = fit_mle(F, ep.actions[0], eta=ETA)
    V = run.qtables.state_values()
    fig_a = plot_value_functions(run.qtables)
    fig_b = plot_value_functions(run.qtables, values=est.w[:, None] * V)
    fig_b.suptitle(f"scaled value functions w·V₁, w = {np.round(est.w, 2).tolist()}")
    grid = simplex_weights(0.1 if run.quick else 0.02)
    ll = np.array([float(log_likelihood(F, ep.actions[0], w, ETA)) for w in grid])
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
    _write(run, "fig3", {"a": fig_a, "b": fig_b, "c": fig_c}, table)


# --------------------------------------------------------------------------------------
# Fig. 4


def fig4(run: Run) -> None:
    """RMS error of the estimated weights across the simplex grid (step 0.1), per estimator."""
    grid = simplex_weights(0.5 if run.quick else 0.1)
    reps = {m: (2 if run.quick else r) for m, r in SWEEP_ESTIMATORS.items()}
    n_rep = max(reps.values())
    weights = np.repeat(grid, n_rep, axis=0)
    ep, _ = walk(run, weights, 300, seed=run.seed)
    rows = []
    jobs = [(i, r, m) for i in range(len(grid)) for r in range(n_rep) for m in reps if r < reps[m]]
    for i, r, m in run.bar(jobs, "fig4 fits"):
        b = i * n_rep + r
        w_hat = estimate(run.qtables.features(ep.states[b]), ep.actions[b], m, seed=b)
        rows.append(
            {
                "grid": i,
                **dict(zip(("w_target", "w_obstacle", "w_walkway"), grid[i], strict=True)),
                "layout": r,
                "estimator": m,
                "rms": float(rms(w_hat, grid[i])),
            }
        )
    df = pd.DataFrame(rows)
    agg = df.groupby(["grid", "estimator"])["rms"].mean().unstack()
    fig = Figure(figsize=(3.6 * len(reps), 3.6), layout="constrained")
    axes = fig.subplots(1, len(reps))
    p = ternary_xy(grid)
    vmax = float(np.nanmax(agg.to_numpy()))
    for ax, m in zip(axes, reps, strict=True):
        sc = ax.scatter(
            p[:, 0],
            p[:, 1],
            c=agg[m].to_numpy(),
            s=120 if run.quick else 90,
            cmap="viridis",
            vmin=0,
            vmax=vmax,
            marker="h",
        )
        ax.set_title(f"{m}: mean RMS {agg[m].mean():.3f}", fontsize=9)
        ax.set_aspect("equal")
        ax.axis("off")
    fig.colorbar(sc, ax=axes, label="RMS error of w")
    fig.suptitle("RMS error across true weights (top: target, left: obstacle, right: walkway)")
    _write(run, "fig4", fig, df)


# --------------------------------------------------------------------------------------
# Fig. 5 and 6


def _trajectory_rms(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """RMS distance (m) between walks of equal length, shape (...)."""
    return np.sqrt(np.mean(np.sum((a - b) ** 2, axis=-1), axis=-1))


def fig5(run: Run) -> None:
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
        ep, lays = walk(run, w[None], 300, seed=run.seed + j)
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
    _write(run, "fig5", fig, pd.DataFrame(rows))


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


def fig6(run: Run) -> None:
    """Across the weight grid: RMS deviation between walks with the same weights (a) and
    between the demonstrator's walk and walks from the estimated weights (b)."""
    from bayes_modirl.inference import fit_mle

    grid = simplex_weights(0.5 if run.quick else 0.1)
    k = 3 if run.quick else 100
    rng = np.random.default_rng(run.seed)
    rows = []
    for i, w in enumerate(run.bar(grid, "fig6 weights")):
        ep, lays = walk(run, w[None], 300, seed=run.seed + i)
        est = fit_mle(run.qtables.features(ep.states[0]), ep.actions[0], eta=ETA).w
        start = {
            "start_xy": np.repeat(ep.xy[:, 0], k, 0),
            "start_heading": np.repeat(ep.heading[:, 0], k),
        }
        same = simulate(lays * k, w, ETA, run.qtables, 300, rng, **start)
        fitted = simulate(lays * k, est, ETA, run.qtables, 300, rng, **start)
        rows.append(
            {
                "grid": i,
                "w_target": w[0],
                "w_obstacle": w[1],
                "w_walkway": w[2],
                "same_weights_rms_m": float(_trajectory_rms(same.xy, ep.xy[0]).mean()),
                "estimated_weights_rms_m": float(_trajectory_rms(fitted.xy, ep.xy[0]).mean()),
            }
        )
    df = pd.DataFrame(rows)
    fig = Figure(figsize=(8, 3.8), layout="constrained")
    axes = fig.subplots(1, 2)
    p = ternary_xy(grid)
    vmax = df[["same_weights_rms_m", "estimated_weights_rms_m"]].to_numpy().max()
    for ax, col, title in zip(
        axes,
        ["same_weights_rms_m", "estimated_weights_rms_m"],
        ["(a) same weights", "(b) estimated weights"],
        strict=True,
    ):
        sc = ax.scatter(p[:, 0], p[:, 1], c=df[col], s=90, marker="h", vmin=0, vmax=vmax)
        ax.set_title(title)
        ax.set_aspect("equal")
        ax.axis("off")
    fig.colorbar(sc, ax=axes, label="RMS deviation from the demonstrator's walk (m)")
    _write(run, "fig6", fig, df)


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
        if m == "walkway":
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


def _error_curve(
    run: Run,
    name: str,
    values: Sequence[float],
    one: Callable[[float, int], tuple[np.ndarray, np.ndarray, np.ndarray]],
    xlabel: str,
    reps: int,
) -> None:
    """Mean ± sd of the RMS error of the MLE over ``reps`` walks for each value."""
    from bayes_modirl.inference import fit_mle

    rows = []
    jobs = [(v, r) for v in values for r in range(reps)]
    for v, r in run.bar(jobs, f"{name} fits"):
        F, actions, w_true = one(v, r)
        w_hat = fit_mle(F, actions, eta=ETA).w
        rows.append({"value": v, "rep": r, "rms": float(rms(w_hat, w_true))})
    df = pd.DataFrame(rows)
    agg = df.groupby("value")["rms"].agg(["mean", "std"])
    fig = Figure(figsize=(5, 3.6), layout="constrained")
    ax = fig.subplots()
    ax.errorbar(agg.index, agg["mean"], yerr=agg["std"], marker="o", capsize=3)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("RMS error of w (MLE, η known)")
    ax.set_ylim(bottom=0)
    ax.grid(alpha=0.3)
    _write(run, name, fig, df)


def _random_weights(rng: np.random.Generator) -> np.ndarray:
    return rng.dirichlet(np.ones(3))


def fig7a(run: Run) -> None:
    """Error against the number of state–action pairs (300 = one 40 m walk)."""
    values = [50, 300] if run.quick else [25, 50, 100, 200, 300, 600, 1200, 2400]
    reps = 2 if run.quick else 100
    longest = max(values)

    def one(v: float, r: int):
        ep, _ = walk(run, PAPER_W[None], longest, seed=run.seed + r)
        T = int(v)
        return run.qtables.features(ep.states[0, :T]), ep.actions[0, :T], PAPER_W

    _error_curve(run, "fig7a", values, one, "state–action pairs", reps)


def fig7b(run: Run) -> None:
    """Error against the state-estimation noise α (area-weighted perturbation)."""
    values = [0.0, 0.5] if run.quick else [0.0, 0.1, 0.25, 0.5, 0.75, 1.0]
    reps = 2 if run.quick else 100
    cfg = run.qtables.config

    def one(v: float, r: int):
        rng = np.random.default_rng(run.seed + r)
        w = _random_weights(rng)
        ep, _ = walk(run, w[None], 300, seed=run.seed + r)
        noisy = perturb_states(ep.states[0], v, cfg, np.random.default_rng(10_000 + r))
        return run.qtables.features(noisy), ep.actions[0], w

    _error_curve(run, "fig7b", values, one, "perturbation probability α", reps)


def _objects_curve(run: Run, name: str, field_: str) -> None:
    values = [10, 50] if run.quick else [10, 20, 30, 40, 50, 60, 70, 80, 90, 100]
    reps = 2 if run.quick else 100

    def one(v: float, r: int):
        rng = np.random.default_rng(run.seed + r)
        w = _random_weights(rng)
        cfg = run.qtables.config.replace(**{field_: int(v)})
        ep, _ = walk(run, w[None], 300, seed=run.seed + r, config=cfg)
        return run.qtables.features(ep.states[0]), ep.actions[0], w

    label = "targets" if field_ == "n_targets" else "obstacles"
    _error_curve(run, name, values, one, f"number of {label} along the walkway", reps)


def fig7c(run: Run) -> None:
    """Error against the number of targets."""
    _objects_curve(run, "fig7c", "n_targets")


def fig7d(run: Run) -> None:
    """Error against the number of obstacles."""
    _objects_curve(run, "fig7d", "n_obstacles")


# --------------------------------------------------------------------------------------


def _write(run: Run, name: str, figs: Figure | dict[str, Figure], table: pd.DataFrame) -> None:
    with staged_folder(run.out) as stage:
        if isinstance(figs, Figure):
            save(figs, stage / f"{name}.png")
        else:
            for k, f in figs.items():
                save(f, stage / f"{name}{k}.png")
        atomic_write(stage / f"{name}.csv", lambda p: table.to_csv(p, index=False))


def reproduce(
    figures: Sequence[str] | str,
    out: Path | str,
    *,
    quick: bool = False,
    seed: int = 0,
    qtables: QTables | None = None,
    progress: bool = True,
) -> list[str]:
    """Reproduce figures of the paper into ``out`` (``"all"`` for every one).

    Returns
    -------
    list of str
        The figures made.
    """
    names = (
        list(FIGURES)
        if figures == "all" or figures == ["all"]
        else list([figures] if isinstance(figures, str) else figures)
    )
    unknown = [f for f in names if f not in FIGURES]
    if unknown:
        raise InputError(
            f"unknown figure {unknown[0]!r} (expected one of {', '.join(FIGURES)}, all)"
        )
    run = Run(Path(out), quick, seed, qtables or load_qtables(), progress)
    for name in names:
        globals()[name](run)
    return names
