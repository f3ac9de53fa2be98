"""Pictures: unit value functions (paper Fig. 3a) and trajectories over layouts (Fig. 2).

Functions return a :class:`matplotlib.figure.Figure` (shown inline in Jupyter) and save it as
PNG when given a ``path``; no global pyplot state is touched.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from bayes_modirl.errors import InputError
from bayes_modirl.workflow.files import atomic_write
from bayes_modirl.world.encoders import encode_object, encode_walkway
from bayes_modirl.world.qtables import QTables

COLORS = {"target": "#e377c2", "obstacle": "#1f77b4", "path": "#bbbbbb", "walker": "#333333"}
#: Colours for object kinds of other worlds, in order of first use.
_MORE_COLORS = ("#ff7f0e", "#2ca02c", "#9467bd", "#8c564b", "#bcbd22", "#17becf", "#d62728")


def kind_color(kind: str) -> str:
    """The drawing colour of a layout kind (the default world's, else a fixed cycle)."""
    if kind not in COLORS:
        used = len([k for k in COLORS if k not in ("target", "obstacle", "path", "walker")])
        COLORS[kind] = _MORE_COLORS[used % len(_MORE_COLORS)]
    return COLORS[kind]


def save(fig: Figure, path: Path | str | None, dpi: int = 120) -> Figure:
    """Save a figure atomically as PNG (if ``path``) and return it."""
    if path is not None:
        atomic_write(path, lambda p: fig.savefig(p, dpi=dpi, format="png", bbox_inches="tight"))
    return fig


def plot_value_functions(
    qtables: QTables, path: Path | str | None = None, *, values: np.ndarray | None = None
) -> Figure:
    """Unit value functions ``V₁⁽ⁿ⁾ = max_a Q₁⁽ⁿ⁾`` of every module (paper Fig. 3a).

    Object modules are drawn in the walker's egocentric frame (walker at the origin facing
    +x, the value of an object at each point); the walkway module over signed distance ρ and
    the walkway direction ψ relative to the heading.

    Parameters
    ----------
    qtables
        Unit Q-tables, values (N, S, A).
    path
        Optional PNG destination.
    values
        Per-module state values (N, S) to draw instead (e.g. weighted, paper Fig. 3b).
    """
    from bayes_modirl.world.modules import ObjectModule, WalkwayModule

    cfg = qtables.config
    if cfg is None:
        raise InputError("value maps need Q-tables of a world (not tables read from a file)")
    v = qtables.state_values() if values is None else np.asarray(values)
    fig = Figure(figsize=(4.2 * len(cfg.modules), 3.8), layout="constrained")
    axes = fig.subplots(1, len(cfg.modules))
    x = np.linspace(-4, 8, 241)
    y = np.linspace(-6, 6, 241)
    X, Y = np.meshgrid(x, y)
    for n, (ax, module) in enumerate(zip(np.atleast_1d(axes), cfg.modules, strict=True)):
        name = module.name
        if isinstance(module, WalkwayModule):
            rho = np.linspace(-6, 6, 241)
            psi = np.deg2rad(np.linspace(-90, 90, 241))
            P, R = np.meshgrid(psi, rho)
            img = v[n][encode_walkway(R, P, cfg)]
            im = ax.imshow(img, origin="lower", aspect="auto", extent=(-90, 90, -6, 6))
            ax.set_xlabel("walkway direction ψ relative to heading (deg, + = left)")
            ax.set_ylabel("signed distance ρ to centre line (m, + = left)")
            ax.axhline(cfg.walkway_width / 2, color="w", lw=0.8, ls="--")
            ax.axhline(-cfg.walkway_width / 2, color="w", lw=0.8, ls="--")
        elif isinstance(module, ObjectModule):
            d = np.hypot(X, Y)
            img = v[n][encode_object(d, np.arctan2(Y, X), cfg)]
            im = ax.imshow(img, origin="lower", extent=(x[0], x[-1], y[0], y[-1]))
            ax.plot([0], [0], marker=(3, 0, -90), color="w", ms=10)
            ax.set_xlabel(f"{module.objects} ahead (m)")
            ax.set_ylabel(f"{module.objects} to the left (m)")
        else:  # a module of the user's own: its values by state index
            size = qtables.n_states[n]
            ax.bar(np.arange(size), v[n][:size], color="#555555")
            ax.set_xlabel("state index")
            ax.set_ylabel("V₁")
            im = None
        ax.set_title(f"{name}: unit value V₁")
        if im is not None:
            fig.colorbar(im, ax=ax, shrink=0.85)
    return save(fig, path)


def plot_trajectories(
    trajectories: pd.DataFrame,
    layout: pd.DataFrame,
    path: Path | str | None = None,
    *,
    subject: str | None = None,
    trials: Sequence[str] | None = None,
    overlays: pd.DataFrame | None = None,
    title: str | None = None,
) -> Figure:
    """Trajectories drawn over their layouts, one panel per trial (paper Fig. 2).

    Parameters
    ----------
    trajectories
        Validated ``trajectories.csv`` table (``subject, trial, x, y``).
    layout
        Validated ``layout.csv`` table.
    path
        Optional PNG destination.
    subject
        Which subject (default: the first).
    trials
        Which trials (default: all of that subject, at most 6).
    overlays
        Further trajectories (same columns, plus an optional ``draw`` column) drawn thin and
        translucent over each panel, e.g. posterior predictive walks.
    title
        Figure title.
    """
    traj = trajectories.astype({"subject": str, "trial": str})
    lay = layout.astype({"trial": str})
    if "subject" in lay.columns:
        lay = lay.astype({"subject": str})
    subject = subject if subject is not None else traj["subject"].iloc[0]
    mine = traj[traj["subject"] == subject]
    if trials is None:
        trials = list(dict.fromkeys(mine["trial"]))[:6]
    trials = [str(t) for t in trials]
    fig = Figure(figsize=(11, 1.9 * len(trials) + 0.6), layout="constrained")
    axes = np.atleast_1d(fig.subplots(len(trials), 1, squeeze=False)[:, 0])
    for ax, trial in zip(axes, trials, strict=True):
        objs = lay[lay["trial"] == trial]
        if "subject" in objs.columns:
            objs = objs[objs["subject"] == subject]
        draw_layout(ax, objs)
        if overlays is not None:
            ov = overlays.astype({"subject": str, "trial": str})
            ov = ov[(ov["subject"] == subject) & (ov["trial"] == trial)]
            for _, g in ov.groupby("draw") if "draw" in ov.columns else [(0, ov)]:
                ax.plot(g["x"], g["y"], color="tab:orange", lw=0.7, alpha=0.35)
        t = mine[mine["trial"] == trial]
        ax.plot(t["x"], t["y"], color=COLORS["walker"], lw=1.4)
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_ylabel(f"trial {trial}\ny (m)")
    axes[-1].set_xlabel("x (m)")
    axes[0].set_title(title or f"subject {subject}")
    kinds = [k for k in dict.fromkeys(layout["kind"]) if k != "path"]
    from matplotlib.lines import Line2D

    handles = [Line2D([], [], marker="o", ls="", color=kind_color(k)) for k in kinds]
    fig.legend(handles, kinds, loc="outside upper right", ncols=len(kinds) or 1, frameon=False)
    return save(fig, path)


def draw_layout(ax: Any, objs: pd.DataFrame) -> None:
    """Draw one trial's layout rows (``layout.csv``'s, one trial) on ``ax``: the walkway as
    a band around its centre line, every other object as a disc of its radius."""
    centre = objs[objs["kind"] == "path"]
    if len(centre) >= 2:
        width = float(centre["width"].iloc[0])
        ax.plot(centre["x"], centre["y"], color=COLORS["path"], lw=1, ls="--", zorder=0)
        ax.fill_between(
            centre["x"],
            centre["y"] - width / 2,
            centre["y"] + width / 2,
            color=COLORS["path"],
            alpha=0.3,
            lw=0,
            zorder=0,
        )
    for kind in dict.fromkeys(objs["kind"]):
        if kind == "path":
            continue
        o = objs[objs["kind"] == kind]
        r = o["radius"].fillna(0.2) if "radius" in o.columns else np.full(len(o), 0.2)
        for (x, y), rad in zip(o[["x", "y"]].to_numpy(), np.asarray(r), strict=True):
            ax.add_patch(_circle((x, y), rad, kind_color(kind)))


def _circle(xy: tuple[float, float], r: float, color: str):
    from matplotlib.patches import Circle

    return Circle(xy, r, color=color, alpha=0.8, lw=0)
