"""A data report before fitting: does the recording fit the world's model of walking?

:func:`check_recording` (``bayes-modirl check trajectories.csv layout.csv --out DIR``) reads
the raw files as ``encode`` does and reports, per trial and overall:

* sampling: samples, duration, median interval (rate), gaps (intervals over 3 × the median),
  missing positions;
* walking speed (path length over duration);
* heading changes per model step (as the encoder finds them: for dense recordings the steps
  fitted to the samples with the gait sway taken out, else the path resampled at the world's
  step length) against the action set, and the share that fall between two actions; the
  gait sway removed from dense recordings;
* the action frequencies the encoder gives;
* the signed distance to the walkway centre line, against its width;
* how close objects of each kind come.

It writes PNG plots, ``check.json`` and ``summary.txt``, and suggests a ``step_length`` and
``turns_deg`` when the data disagree with the world's (see :func:`suggest_world`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from bayes_modirl.workflow.encode import TrialLayouts, encode_study, layouts_from_table
from bayes_modirl.workflow.files import staged_folder
from bayes_modirl.workflow.io import read_layout, read_trajectories
from bayes_modirl.workflow.plots import kind_color
from bayes_modirl.world.config import WorldConfig
from bayes_modirl.world.geometry import wrap_angle
from bayes_modirl.world.kinematics import (
    MIN_SAMPLES_PER_STEP,
    is_dense,
    samples_per_step,
    track_steps,
    usable_times,
)
from bayes_modirl.world.layout import scene_objects
from bayes_modirl.world.trajectory import resample_by_arc_length, times_along_path

__all__ = [
    "CheckReport",
    "check_recording",
    "recording_route",
    "step_turns",
    "suggest_turns",
    "suggest_world",
]

#: An interval longer than this many times the trial's median is a gap.
GAP_FACTOR = 3.0
#: Objects within this distance (m) of the walker count as coming near.
NEAR_M = 1.0


@dataclass
class CheckReport:
    """What :func:`check_recording` measured.

    Attributes
    ----------
    trials
        One row per trial: ``subject, trial, samples, missing, duration_s, rate_hz, gaps,
        max_gap_s, length_m, speed_m_s, sample_spacing_m``.
    turns_deg
        Heading change of every model step (degrees), shape (T,).
    between
        Share of the heading changes nearer the midpoint between two neighbouring actions
        than either action (more than a quarter of the spacing away from both).
    action_share
        Share of each action in the encoded steps, shape (A,).
    walkway
        Signed distance of every resampled point to its walkway's centre line in half-widths
        of that walkway (``|·| ≤ 1`` is on it), shape (T,) (empty without a walkway).
    nearest_m
        Per layout kind: distance of every resampled point to the nearest object, shape (T,).
    suggestion
        Suggested world settings (``step_length``, ``turns_deg``) and why, or empty when the
        data agree with the world.
    sway
        Per dense trial (steps fitted to the samples): the removed gait sway's
        root-mean-square amplitude (m) and frequency (Hz), shape (D, 2).
    route
        How to fit the recording (:func:`recording_route`): ``route`` (``"fit-sparse"`` or
        ``"encode + fit"``), ``why``, ``commands`` (the command lines to run) and
        ``alternative`` (a second option and what it changes, or ``None``).
    """

    trials: pd.DataFrame
    turns_deg: np.ndarray
    between: float
    action_share: np.ndarray
    walkway: np.ndarray
    nearest_m: dict[str, np.ndarray]
    config: WorldConfig
    suggestion: dict[str, Any] = field(default_factory=dict)
    sway: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    route: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        """JSON-serialisable summary (what ``check.json`` holds)."""
        t = self.trials
        cfg = self.config
        return {
            "trials": len(t),
            "samples": int(t["samples"].sum()),
            "missing_positions": int(t["missing"].sum()),
            "median_rate_hz": float(t["rate_hz"].median()),
            "gaps": int(t["gaps"].sum()),
            "max_gap_s": float(t["max_gap_s"].max()),
            "median_speed_m_s": float(t["speed_m_s"].median()),
            "median_sample_spacing_m": float(t["sample_spacing_m"].median()),
            "step_length": cfg.step_length,
            "turns_deg": list(cfg.turns_deg),
            "turn_sd_deg": float(np.std(self.turns_deg)) if self.turns_deg.size else None,
            "share_between_actions": self.between,
            "action_share": [float(x) for x in self.action_share],
            **({"actions": _action_names(cfg)} if cfg.speeds else {}),
            "walkway_median_abs_half_widths": (
                float(np.median(np.abs(self.walkway))) if self.walkway.size else None
            ),
            "share_on_walkway": (
                float(np.mean(np.abs(self.walkway) <= 1.0)) if self.walkway.size else None
            ),
            "share_near": {
                k: float(np.mean(v < NEAR_M)) if v.size else None for k, v in self.nearest_m.items()
            },
            "fitted_trials": len(self.sway),
            "sway_rms_m": float(np.median(self.sway[:, 0])) if len(self.sway) else None,
            "sway_hz": float(np.nanmedian(self.sway[:, 1])) if len(self.sway) else None,
            "suggestion": self.suggestion,
            "route": self.route,
        }

    def __str__(self) -> str:
        j = self.to_json()
        lines = [
            f"{j['trials']} trials, {j['samples']} samples "
            f"({j['missing_positions']} without a position), median rate "
            f"{j['median_rate_hz']:.3g} Hz, {j['gaps']} gaps (longest {j['max_gap_s']:.3g} s)",
            f"walking speed {j['median_speed_m_s']:.3g} m/s (median over trials); samples "
            f"{j['median_sample_spacing_m']:.3g} m apart; model step {j['step_length']:g} m",
            f"heading change per model step: sd {j['turn_sd_deg']:.3g}°; "
            f"{100 * j['share_between_actions']:.0f} % between two of the actions "
            f"{', '.join(f'{t:g}' for t in j['turns_deg'])}°",
            "actions: "
            + ", ".join(
                f"{a} {100 * p:.0f} %"
                for a, p in zip(_action_names(self.config), j["action_share"], strict=True)
            ),
        ]
        if j["fitted_trials"]:
            lines.insert(
                2,
                f"{j['fitted_trials']} dense trials: steps fitted to the samples, gait sway "
                f"of {100 * j['sway_rms_m']:.1f} cm rms at {j['sway_hz']:.2f} Hz taken out",
            )
        if j["walkway_median_abs_half_widths"] is not None:
            lines.append(
                "walkway: median distance to the centre line "
                f"{j['walkway_median_abs_half_widths']:.2f} half-widths; "
                f"{100 * j['share_on_walkway']:.0f} % of steps on it"
            )
        for k, v in j["share_near"].items():
            if v is not None:
                lines.append(f"{k}: within {NEAR_M:g} m on {100 * v:.0f} % of steps")
        # for a sparse recording the step length is the route's second option
        sparse = self.route.get("route") == "fit-sparse"
        shown = {k: v for k, v in self.suggestion.items() if not (sparse and k == "step_length")}
        if set(shown) - {"why"}:
            lines.append(
                "suggested world: "
                + ", ".join(f"{k} = {v}" for k, v in shown.items() if k != "why")
                + f" ({self.suggestion['why']})"
            )
        else:
            lines.append("the data agree with the world's step length and action set")
        if self.route:
            lines.append(f"route: {self.route['route']} ({self.route['why']}):")
            lines += [f"  {c}" for c in self.route["commands"]]
            if self.route["alternative"]:
                lines.append(f"or: {self.route['alternative']}")
        return "\n".join(lines)


def _between(turns: np.ndarray, actions_deg: np.ndarray) -> float:
    """Share of turns more than a quarter of the local spacing away from every action."""
    if not turns.size:
        return 0.0
    acts = np.sort(actions_deg)
    spacing = np.median(np.diff(acts)) if len(acts) > 1 else 1.0
    inside = (turns > acts[0]) & (turns < acts[-1])
    d = np.min(np.abs(turns[:, None] - acts[None]), axis=1)
    return float(np.mean(inside & (d > spacing / 4)))


def suggest_world(
    sample_spacing_m: float, turns_deg: np.ndarray, cfg: WorldConfig
) -> dict[str, Any]:
    """World settings that suit a recording better, or ``{}`` when the world's fit.

    * **step length**: a model step shorter than the distance between samples sees turns that
      were never recorded (the path between two samples is a straight line), so when samples
      lie more than 1.5 model steps apart the suggestion is one model step per sample (the
      median spacing);
    * **turns**: when 95 % of the heading changes at the (suggested) step length lie within
      half the largest turn, or 5 % lie beyond 1.5 times it, the suggestion is the same
      number of actions spread evenly up to the 95th percentile of ``|heading change|``
      (rounded to 5°).

    Parameters
    ----------
    sample_spacing_m
        Median distance between consecutive samples (m).
    turns_deg
        Heading changes per model step at the suggested step length (degrees), shape (T,).
    cfg
        The world.

    Returns
    -------
    dict
        ``step_length``, ``turns_deg`` (those that change) and ``why``.
    """
    out: dict[str, Any] = {}
    why = []
    if sample_spacing_m > 1.5 * cfg.step_length:
        out["step_length"] = round(float(sample_spacing_m), 3)
        why.append(
            f"samples are {sample_spacing_m:.3g} m apart, more than the model's "
            f"{cfg.step_length:g} m steps: turns within a sample interval are not observed"
        )
    turns = suggest_turns(turns_deg, cfg)
    if turns is not None:
        out["turns_deg"], reason = turns
        why.append(reason)
    if out:
        out["why"] = "; ".join(why)
    return out


def suggest_turns(
    turns_deg: np.ndarray, cfg: WorldConfig, *, factor: float = 1.5
) -> tuple[list[float], str] | None:
    """An action set that suits the heading changes better, or ``None`` when the world's do.

    When 95 % of ``turns_deg`` lie within half the largest turn, or 5 % beyond ``factor``
    times it, the suggestion is the same number of actions spread evenly up to the 95th
    percentile of ``|heading change|`` (rounded to 5°).

    Parameters
    ----------
    turns_deg
        Heading changes per model step (degrees), shape (T,).
    cfg
        The world.
    factor
        How far beyond the largest turn the 95th percentile may lie.

    Returns
    -------
    tuple or None
        The suggested ``turns_deg`` and the reason, in words.
    """
    if not turns_deg.size:
        return None
    q95 = float(np.quantile(np.abs(turns_deg), 0.95))
    largest = float(np.max(np.abs(cfg.turns_deg)))
    if 0.5 * largest <= q95 <= factor * largest:
        return None
    top = max(5.0, 5.0 * round(q95 / 5.0))
    turns = [float(x) for x in np.round(np.linspace(-top, top, cfg.n_actions), 1)]
    reason = f"95 % of the heading changes are within ±{q95:.3g}°, the largest turn is {largest:g}°"
    return turns, reason


def step_turns(xy: np.ndarray, step_length: float) -> np.ndarray:
    """Heading changes (degrees) of a path resampled every ``step_length`` of arc,
    shape (T,), for positions ``xy`` of shape (K, 2)."""
    p = resample_by_arc_length(np.asarray(xy, float), step_length)
    if len(p) < 3:
        return np.zeros(0)
    heading = np.arctan2(*np.diff(p, axis=0).T[::-1])
    return np.rad2deg(wrap_angle(np.diff(heading)))


def recording_route(
    samples_per_step: float,
    has_times: bool,
    names: tuple[str, str, str | None],
    suggestion: dict[str, Any],
    *,
    headings: bool = False,
    points_only: bool = True,
    speeds: bool = False,
) -> dict[str, Any]:
    """How to fit a recording: dense ones are encoded and fitted, sparse ones fitted as
    they are with the decisions between samples summed out. A recording of one sample
    per model step with the walker's headings (a simulator's files) holds the steps
    themselves, and is encoded; so is one among walls or moving objects, which the sparse
    fit does not take (with one model step per sample interval, the world's step length
    about the samples' spacing).

    Parameters
    ----------
    samples_per_step
        Median samples per model step over the trials.
    has_times
        Whether every trial has usable sample times (``fit-sparse`` needs them).
    names
        The trajectories' and the layout's file names, and the world file's (or ``None``).
    suggestion
        From :func:`suggest_world`.
    headings
        Whether the recording has a ``heading`` column.
    points_only
        Whether every layout object is a point that does not move.
    speeds
        Whether the world has speeds in its action set (steps in time, encoded).

    Returns
    -------
    dict
        ``route``, ``why``, ``commands`` and ``alternative`` (see :class:`CheckReport`).
    """
    traj, layout, world = names
    w = f" --world {world}" if world else ""
    if speeds:
        return {
            "route": "encode + fit",
            "why": "the world has speeds in its action set: one model step per step_seconds, "
            "each step's speed and turn read from the samples (fit-sparse walks one speed)",
            "commands": [
                f"bayes-modirl encode {traj} {layout}{w} --out steps.csv",
                "bayes-modirl fit steps.csv --hierarchical --out fit/",
            ],
            "alternative": None,
        }
    own_steps = headings and abs(samples_per_step - 1.0) < 0.1
    sparse = samples_per_step < MIN_SAMPLES_PER_STEP and has_times and not own_steps
    if sparse and not points_only:
        return {
            "route": "encode + fit",
            "why": f"{samples_per_step:.2g} samples per model step, among walls or moving "
            "objects, which fit-sparse does not take yet: each sample interval is about one "
            "decision when the world's step length is the samples' spacing",
            "commands": [
                f"bayes-modirl encode {traj} {layout}{w} --out steps.csv",
                "bayes-modirl fit steps.csv --hierarchical --out fit/",
            ],
            "alternative": None,
        }
    if sparse:
        step = suggestion.get("step_length")
        return {
            "route": "fit-sparse",
            "why": f"{samples_per_step:.2g} samples per model step, fewer than "
            f"{MIN_SAMPLES_PER_STEP:g}: the decisions between two samples are not observed, "
            "and fit-sparse sums over them",
            "commands": [f"bayes-modirl fit-sparse {traj} {layout}{w} --out fit/"],
            "alternative": None
            if step is None
            else (
                f"encode with step_length = {step} in a world file (one model step per "
                f"sample), then `bayes-modirl encode {traj} {layout} --world world.toml "
                "--out steps.csv` and `bayes-modirl fit steps.csv`: each sample interval is "
                "then one decision, the Q-tables those of the longer step, and the turns "
                "between samples are no longer summed over"
            ),
        }
    if own_steps:
        why = "one sample per model step with the walker's headings: the samples are its steps"
    elif has_times:
        why = f"{samples_per_step:.2g} samples per model step: the steps are fitted to the samples"
    else:
        why = "no usable sample times: the path is resampled every step length"
    return {
        "route": "encode + fit",
        "why": why,
        "commands": [
            f"bayes-modirl encode {traj} {layout}{w} --out steps.csv",
            "bayes-modirl fit steps.csv --by-subject --out fit/",
        ],
        "alternative": None,
    }


def _layout_keys(traj: pd.DataFrame, layouts: TrialLayouts) -> list[tuple]:
    """The layout key of every trial of a recording."""
    pairs = traj[["subject", "trial"]].drop_duplicates().astype(str).itertuples(index=False)
    return [tuple(p) if layouts.per_subject else (p[1],) for p in pairs]


def _trial_table(traj: pd.DataFrame) -> pd.DataFrame:
    rows = []
    for (subject, trial), g in traj.groupby(["subject", "trial"], sort=False):
        ok = g[["x", "y"]].notna().all(axis=1).to_numpy()
        xy = g.loc[ok, ["x", "y"]].to_numpy()
        t = g["t"].to_numpy()[ok] if "t" in g.columns else np.full(len(xy), np.nan)
        order = np.argsort(t, kind="stable") if np.isfinite(t).all() else np.arange(len(t))
        xy, t = xy[order], t[order]
        spacing = np.hypot(*np.diff(xy, axis=0).T) if len(xy) > 1 else np.zeros(0)
        dt = np.diff(t)
        med = float(np.median(dt)) if dt.size and np.isfinite(dt).all() else np.nan
        duration = float(t[-1] - t[0]) if len(t) and np.isfinite(t).all() else np.nan
        length = float(spacing.sum())
        rows.append(
            {
                "subject": subject,
                "trial": trial,
                "samples": len(g),
                "missing": int((~ok).sum()),
                "duration_s": duration,
                "rate_hz": 1.0 / med if med > 0 else np.nan,
                "gaps": int(np.sum(dt > GAP_FACTOR * med)) if med > 0 else 0,
                "max_gap_s": float(dt.max()) if dt.size else np.nan,
                "length_m": length,
                "speed_m_s": length / duration if duration > 0 else np.nan,
                "sample_spacing_m": float(np.median(spacing)) if spacing.size else np.nan,
            }
        )
    return pd.DataFrame(rows)


def _samples_per_step(traj: pd.DataFrame, cfg: WorldConfig) -> float:
    """The median over trials of the samples per model step (0 without usable times)."""
    if "t" not in traj.columns:
        return 0.0
    values = []
    for _, g in traj.groupby(["subject", "trial"], sort=False):
        g = g.dropna(subset=["x", "y"]).sort_values("t", kind="stable")
        t = g["t"].to_numpy(float)
        if usable_times(t):
            values.append(samples_per_step(t, g[["x", "y"]].to_numpy(float), cfg.step_length))
    return float(np.median(values)) if values else 0.0


def _geometry(
    traj: pd.DataFrame, layouts: TrialLayouts, cfg: WorldConfig, step: float
) -> tuple[np.ndarray, np.ndarray, dict[str, np.ndarray], np.ndarray]:
    """Heading changes (deg), walkway distances (in half-widths of each trial's walkway),
    nearest-object distances (m) per resampled point, and the sway of dense trials."""
    per_subject = layouts.per_subject
    turns, rho, sway = [], [], []
    near: dict[str, list[np.ndarray]] = {k: [] for k in cfg.object_kinds}
    for (subject, trial), g in traj.groupby(["subject", "trial"], sort=False):
        g = g.dropna(subset=["x", "y"])
        if "t" in g.columns and g["t"].notna().all():
            g = g.sort_values("t", kind="stable")
        xy = g[["x", "y"]].to_numpy()
        p = resample_by_arc_length(xy, step)
        if len(p) < 3:
            continue
        t = g["t"].to_numpy() if "t" in g.columns else None
        if is_dense(t, xy, step):
            ts = track_steps(t, xy, cfg.replace(step_length=step))
            turns.append(np.rad2deg(ts.turns))
            sway.append((ts.sway, ts.sway_hz))
        else:
            turns.append(step_turns(xy, step))
        lay = layouts.get((subject, trial) if per_subject else (trial,))
        if lay is None:
            continue
        if lay.walkway is not None:
            r = lay.walkway.locate(p)[0]
            rho.append(r / (lay.walkway.width / 2))  # in half-widths: |·| ≤ 1 is on it
        times = None
        if lay.moves and usable_times(t):
            times = times_along_path(xy, t, len(p), cfg.replace(step_length=step))
        elif lay.moves:
            continue  # (encoding names the missing times)
        objs, alive, _ = scene_objects(lay, list(near), p, times, subject)
        for k in near:
            if alive[k].any():
                d = np.hypot(*(p[:, None] - objs[k]).transpose(2, 0, 1))
                near[k].append(np.where(alive[k], d, np.inf).min(1))
    cat = lambda xs: np.concatenate(xs) if xs else np.zeros(0)  # noqa: E731
    sway_ = np.array(sway, float).reshape(-1, 2)
    return cat(turns), cat(rho), {k: cat(v) for k, v in near.items()}, sway_


def check_recording(
    trajectories: Path | str,
    layout: Path | str,
    out: Path | str | None = None,
    config: WorldConfig | None = None,
    world_file: Path | str | None = None,
) -> CheckReport:
    """Report on a recording before fitting it; optionally write the report to a folder.

    Parameters
    ----------
    trajectories, layout
        ``trajectories.csv`` and ``layout.csv`` (validated as ``encode`` does).
    out
        Folder for ``summary.txt``, ``check.json``, ``trials.csv`` and the plots
        ``sampling.png``, ``turns.png``, ``walkway.png``, ``objects.png`` (written together,
        only when all are complete).
    config
        The world (default :class:`WorldConfig()`).
    world_file
        The world file ``config`` came from, named in the commands of the report's route.

    Returns
    -------
    CheckReport
    """
    cfg = config or WorldConfig()
    traj = read_trajectories(trajectories)
    lay = read_layout(layout, cfg.object_kinds)
    trials = _trial_table(traj)
    steps, _ = encode_study(traj, lay, cfg, names=(str(trajectories), str(layout)))
    spacing = float(trials["sample_spacing_m"].median())
    first = suggest_world(spacing, np.zeros(0), cfg)
    step = first.get("step_length", cfg.step_length)
    layouts = layouts_from_table(lay, str(layout), cfg)
    turns, rho, near, sway = _geometry(traj, layouts, cfg, step)
    share = np.bincount(steps["action"], minlength=cfg.n_actions) / max(len(steps), 1)
    suggestion = suggest_world(spacing, turns, cfg)
    route = recording_route(
        _samples_per_step(traj, cfg),
        "t" in traj.columns and bool(trials["rate_hz"].notna().all()),
        (str(trajectories), str(layout), None if world_file is None else str(world_file)),
        suggestion,
        headings="heading" in traj.columns,
        points_only=all(layouts[k].only_points for k in _layout_keys(traj, layouts)),
        speeds=bool(cfg.speeds),
    )
    report = CheckReport(
        trials,
        turns,
        _between(turns, np.asarray(cfg.turns_deg)),
        share,
        rho,
        near,
        cfg,
        suggestion,
        sway,
        route,
    )
    if out is not None:
        write_check(report, out)
    return report


def write_check(report: CheckReport, out: Path | str) -> list[Path]:
    """Write a :class:`CheckReport`'s text, JSON, table and plots into a folder."""
    out = Path(out)
    figures = {
        "sampling.png": _plot_sampling(report),
        "turns.png": _plot_turns(report),
        "walkway.png": _plot_walkway(report),
        "objects.png": _plot_objects(report),
    }
    with staged_folder(out) as stage:
        (stage / "summary.txt").write_text(str(report) + "\n")
        (stage / "check.json").write_text(json.dumps(report.to_json(), indent=2) + "\n")
        report.trials.to_csv(stage / "trials.csv", index=False)
        for name, fig in figures.items():
            fig.savefig(stage / name, dpi=110)
    return [out / n for n in ("summary.txt", "check.json", "trials.csv", *figures)]


def _plot_sampling(r: CheckReport) -> Figure:
    fig = Figure(figsize=(10, 3.2), layout="constrained")
    ax = fig.subplots(1, 3, sharex=True)
    t = r.trials
    x = np.arange(1, len(t) + 1)
    panels = (
        ("rate_hz", "sampling rate (Hz)", None),
        ("speed_m_s", "walking speed (m/s)", None),
        ("sample_spacing_m", "median distance between samples (m)", r.config.step_length),
    )
    for a, (col, label, line) in zip(ax, panels, strict=True):
        a.plot(x, t[col], "o", color="#555555", ms=3)
        a.set_ylabel(label)
        a.set_xlabel("trial (in file order)")
        if line is not None:
            a.axhline(line, color="C3", lw=1, label="model step")
            a.legend(frameon=False)
    fig.suptitle(f"{len(t)} trials; {int(t['gaps'].sum())} gaps, {int(t['missing'].sum())} missing")
    return fig


def _action_names(cfg: WorldConfig) -> list[str]:
    """Short names of the actions: ``+15°``, or with speeds ``WorldConfig.action_labels``."""
    return list(cfg.action_labels) if cfg.speeds else [f"{t:+g}°" for t in cfg.turns_deg]


def _plot_turns(r: CheckReport) -> Figure:
    fig = Figure(figsize=(10, 3.4), layout="constrained")
    ax = fig.subplots(1, 2, width_ratios=(2, 1))
    lim = max(90.0, 1.5 * float(np.max(np.abs(r.config.turns_deg))))
    ax[0].hist(np.clip(r.turns_deg, -lim, lim), bins=np.linspace(-lim, lim, 73), color="#555555")
    for a in r.config.turns_deg:
        ax[0].axvline(a, color="C3", lw=1)
    ax[0].set_xlabel("heading change per model step (deg, + = left); red: the actions")
    ax[0].set_ylabel("steps")
    ax[0].set_title(f"{100 * r.between:.0f} % between two actions")
    ax[1].bar(_action_names(r.config), r.action_share, color="#555555")
    if r.config.speeds:
        ax[1].tick_params(axis="x", labelrotation=90, labelsize=7)
    ax[1].set_ylabel("share of encoded steps")
    ax[1].set_title("actions")
    return fig


def _plot_walkway(r: CheckReport) -> Figure:
    fig = Figure(figsize=(5, 3.2), layout="constrained")
    ax = fig.subplots()
    if r.walkway.size:
        ax.hist(np.clip(r.walkway, -6, 6), bins=np.linspace(-6, 6, 61), color="#555555")
        for s in (-1, 1):
            ax.axvline(s, color="C3", lw=1)
        ax.set_xlabel("signed distance to the centre line (half-widths, + = left); red: edges")
        ax.set_ylabel("steps")
    else:
        ax.text(0.5, 0.5, "no walkway in the layout", ha="center", transform=ax.transAxes)
    return fig


def _plot_objects(r: CheckReport) -> Figure:
    fig = Figure(figsize=(5, 3.2), layout="constrained")
    ax = fig.subplots()
    bins = np.linspace(0, 5, 51)
    for k, d in r.nearest_m.items():
        if d.size:
            ax.hist(np.clip(d, 0, 5), bins=bins, histtype="step", color=kind_color(k), label=k)
    ax.axvline(r.config.contact_radius, color="k", lw=0.8, ls="--", label="contact")
    ax.set_xlabel("distance to the nearest object of each kind (m)")
    ax.set_ylabel("steps")
    ax.legend(frameon=False)
    return fig
