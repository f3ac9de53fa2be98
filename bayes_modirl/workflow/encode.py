"""Encoding raw trajectory CSVs (``trajectories.csv`` + ``layout.csv``) into ``steps.csv``."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from bayes_modirl.errors import InputError
from bayes_modirl.workflow.io import state_columns
from bayes_modirl.world.config import WorldConfig
from bayes_modirl.world.geometry import Walkway
from bayes_modirl.world.layout import Layout
from bayes_modirl.world.trajectory import encode_trajectory, resample_by_arc_length

#: Fewest usable samples a trial needs (two steps of arc length after resampling).
MIN_SAMPLES = 3
#: Most model steps in one trial (133 km at the default step length): a longer path means
#: positions that are not in metres, or a stray sample, and would not fit in memory.
MAX_STEPS = 1_000_000


@dataclass
class EncodingReport:
    """What encoding did: sizes and every sample it dropped.

    Attributes
    ----------
    n_trials, n_steps
        Trials encoded and steps produced.
    dropped_samples
        Samples with missing x or y, per (subject, trial).
    """

    n_trials: int = 0
    n_steps: int = 0
    dropped_samples: dict[tuple[str, str], int] = field(default_factory=dict)

    @property
    def n_dropped(self) -> int:
        """Total samples dropped for missing positions."""
        return sum(self.dropped_samples.values())

    def __str__(self) -> str:
        s = f"encoded {self.n_trials} trials into {self.n_steps} steps"
        if self.n_dropped:
            s += f"; dropped {self.n_dropped} samples with missing x or y"
        return s


def layouts_from_table(layout: pd.DataFrame, where: str = "layout") -> dict[tuple, Layout]:
    """Build a :class:`Layout` per trial (or per subject and trial) of a validated table.

    Returns
    -------
    dict
        Keys ``(trial,)`` or ``(subject, trial)`` (text), values :class:`Layout`.
    """
    keys = ["subject", "trial"] if "subject" in layout.columns else ["trial"]
    out: dict[tuple, Layout] = {}
    for key, g in layout.groupby(keys, sort=False):
        key = key if isinstance(key, tuple) else (key,)
        path = g[g["kind"] == "path"]
        label = ", ".join(f"{k} {v}" for k, v in zip(keys, key, strict=True))
        if len(path) < 2:
            raise InputError(
                f"{where}: {label} needs at least two 'path' rows (the walkway centre line)"
            )
        widths = path["width"].unique()
        if len(widths) != 1:
            raise InputError(f"{where}: {label} has path rows of different widths")
        pts = path[["x", "y"]].to_numpy()
        seg = np.diff(pts, axis=0)
        if np.any(np.hypot(*seg.T) == 0):
            raise InputError(f"{where}: {label} repeats a walkway centre-line point")
        with np.errstate(over="ignore", under="ignore"):
            seg2 = np.sum(seg**2, axis=1)  # what the walkway geometry divides by
        if not np.all(np.isfinite(seg2) & (seg2 > 0)):
            raise InputError(
                f"{where}: {label} has walkway centre-line points too close together or too "
                "far apart to measure (positions are in metres)"
            )
        out[tuple(str(k) for k in key)] = Layout(
            Walkway(pts, float(widths[0])),
            g.loc[g["kind"] == "target", ["x", "y"]].to_numpy(),
            g.loc[g["kind"] == "obstacle", ["x", "y"]].to_numpy(),
        )
    return out


def encode_study(
    trajectories: pd.DataFrame,
    layout: pd.DataFrame,
    config: WorldConfig | None = None,
    *,
    names: tuple[str, str] = ("trajectories", "layout"),
) -> tuple[pd.DataFrame, EncodingReport]:
    """Encode validated trajectory and layout tables into an encoded-steps table.

    Parameters
    ----------
    trajectories
        From :func:`~bayes_modirl.workflow.io.read_trajectories`; samples of a trial are
        ordered by ``t`` when present, else kept in file order.
    layout
        From :func:`~bayes_modirl.workflow.io.read_layout`: per trial, or per subject and
        trial when it has a ``subject`` column.
    config
        World configuration (default :class:`WorldConfig()`).
    names
        File names used in error messages.

    Returns
    -------
    steps : pandas.DataFrame
        ``subject, trial, step, action, s_<module>...``.
    report : EncodingReport
    """
    cfg = config or WorldConfig()
    layouts = layouts_from_table(layout, names[1])
    per_subject = "subject" in layout.columns
    report = EncodingReport()
    frames = []
    for (subject, trial), g in trajectories.groupby(["subject", "trial"], sort=False):
        where = f"{names[0]}: subject {subject}, trial {trial}"
        key = (subject, trial) if per_subject else (trial,)
        if key not in layouts:
            raise InputError(
                f"{names[1]}: no layout for "
                + (f"subject {subject}, trial {trial}" if per_subject else f"trial {trial}")
                + f" (needed by {names[0]})"
            )
        if "t" in g.columns and g["t"].notna().all():
            g = g.sort_values("t", kind="stable")
        ok = g["x"].notna() & g["y"].notna()
        if (~ok).any():
            report.dropped_samples[(subject, trial)] = int((~ok).sum())
        g = g[ok]
        if len(g) < MIN_SAMPLES:
            raise InputError(
                f"{where} has {len(g)} usable samples; at least {MIN_SAMPLES} are needed"
            )
        h0 = None
        if "heading" in g.columns and np.isfinite(g["heading"].iloc[0]):
            h0 = float(g["heading"].iloc[0])
        xy = g[["x", "y"]].to_numpy()
        with np.errstate(over="ignore", invalid="ignore"):
            length = float(np.hypot(*np.diff(xy, axis=0).T).sum())
        if not length <= MAX_STEPS * cfg.step_length:
            raise InputError(
                f"{where}: the path is {length:.3g} m long, more than {MAX_STEPS} model steps "
                "(positions must be in metres; check for a stray sample)"
            )
        # the steps encoding will give, checked first: with none it has nothing to index
        n_steps = len(resample_by_arc_length(xy, cfg.step_length)) - 1 - (h0 is None)
        if n_steps < 1:
            raise InputError(
                f"{where} is shorter than two model steps ({2 * cfg.step_length:g} m of path)"
            )
        enc = encode_trajectory(xy, layouts[key], cfg, initial_heading=h0)
        df = pd.DataFrame(
            {
                "subject": subject,
                "trial": trial,
                "step": np.arange(len(enc.actions)),
                "action": enc.actions,
            }
        )
        for n, c in enumerate(state_columns(cfg.modules)):
            df[c] = enc.states[:, n]
        frames.append(df)
        report.n_trials += 1
        report.n_steps += len(df)
    return pd.concat(frames, ignore_index=True), report


def encode_files(
    trajectories: Path | str, layout: Path | str, config: WorldConfig | None = None
) -> tuple[pd.DataFrame, EncodingReport]:
    """Read, validate and encode ``trajectories.csv`` and ``layout.csv``."""
    from bayes_modirl.workflow.io import read_layout, read_trajectories

    return encode_study(
        read_trajectories(trajectories),
        read_layout(layout),
        config,
        names=(str(trajectories), str(layout)),
    )
