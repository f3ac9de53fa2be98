"""Encoding raw trajectory CSVs (``trajectories.csv`` + ``layout.csv``) into ``steps.csv``.

Dense recordings (a tracker's samples, at least
:data:`~bayes_modirl.world.kinematics.MIN_SAMPLES_PER_STEP` per model step, with times) have
their steps fitted by :func:`~bayes_modirl.world.kinematics.track_steps` (step times, a
least-squares spline, decoded turns, the gait sway removed); sparser ones, and files without
times, are resampled by arc length (:func:`~bayes_modirl.world.trajectory.encode_trajectory`).
``smooth`` chooses: ``None`` decides per trial, ``0`` always resamples by arc length, a number
of seconds fits every trial with the spline's knots that far apart.

Long recordings are read in chunks of rows and written trial by trial
(:func:`encode_to_csv`), so that memory stays bounded however long the file; a trial may
straddle chunks. The steps are the same as those of reading the whole file.
"""

from __future__ import annotations

import itertools
import sys
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pandas as pd

from bayes_modirl.errors import InputError
from bayes_modirl.workflow.io import state_columns
from bayes_modirl.world.config import WorldConfig
from bayes_modirl.world.geometry import Walkway
from bayes_modirl.world.kinematics import is_dense, path_steps, track_steps, usable_times
from bayes_modirl.world.layout import Layout, Tracks
from bayes_modirl.world.trajectory import (
    EncodedTrial,
    encode_steps,
    encode_timed,
    encode_trajectory,
    resample_by_arc_length,
)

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
    fitted
        Per (subject, trial) whose steps were fitted to dense samples: the removed gait
        sway's root-mean-square amplitude (m) and frequency (Hz).
    """

    n_trials: int = 0
    n_steps: int = 0
    dropped_samples: dict[tuple[str, str], int] = field(default_factory=dict)
    fitted: dict[tuple[str, str], tuple[float, float]] = field(default_factory=dict)

    @property
    def n_dropped(self) -> int:
        """Total samples dropped for missing positions."""
        return sum(self.dropped_samples.values())

    def __str__(self) -> str:
        s = f"encoded {self.n_trials} trials into {self.n_steps} steps"
        if self.n_dropped:
            s += f"; dropped {self.n_dropped} samples with missing x or y"
        if self.fitted:
            sway = np.array(list(self.fitted.values()))
            s += (
                f"; {len(self.fitted)} dense trials had their steps fitted (gait sway of "
                f"{100 * np.median(sway[:, 0]):.1f} cm rms at {np.nanmedian(sway[:, 1]):.2f} Hz "
                "removed)"
            )
        return s


def layouts_from_table(
    layout: pd.DataFrame, where: str = "layout", config: WorldConfig | None = None
) -> TrialLayouts:
    """Build a :class:`Layout` per trial (or per subject and trial) of a validated table.

    Parameters
    ----------
    layout
        From :func:`~bayes_modirl.workflow.io.read_layout`.
    where
        Name used in messages.
    config
        World configuration: its object kinds are kept, and ``path`` rows are required
        only when one of its modules needs the walkway (default :class:`WorldConfig()`).

    Returns
    -------
    TrialLayouts
        A mapping with keys ``(trial,)`` or ``(subject, trial)`` (text) and values
        :class:`Layout`; rows with an empty subject are in every subject's layout of their
        trial.
    """
    return TrialLayouts(layout, where, config or WorldConfig())


class TrialLayouts(Mapping):
    """The layouts of a validated ``layout.csv`` table, built when first asked for.

    Keys are ``(trial,)``, or ``(subject, trial)`` when the table has a ``subject`` column;
    a subject's layout of a trial is its own rows and the trial's rows without a subject
    (built once per trial and shared, so that a crowd's tracks are not rebuilt per walker).
    """

    def __init__(self, layout: pd.DataFrame, where: str, cfg: WorldConfig) -> None:
        self.cfg, self.where = cfg, where
        self.per_subject = "subject" in layout.columns
        self.table = layout
        self._rows: dict[tuple, np.ndarray] = {}
        self._shared: dict[str, np.ndarray] = {}
        keys = ["subject", "trial"] if self.per_subject else ["trial"]
        for key, rows in layout.groupby(keys, sort=False).indices.items():
            key = tuple(str(k) for k in (key if isinstance(key, tuple) else (key,)))
            if self.per_subject and key[0] == "":
                self._shared[key[1]] = rows
            else:
                self._rows[key] = rows
        self._built: dict[tuple, Layout] = {}

    def __contains__(self, key: object) -> bool:
        if not isinstance(key, tuple):
            return False
        return key in self._rows or (self.per_subject and len(key) == 2 and key[1] in self._shared)

    def __getitem__(self, key: tuple) -> Layout:
        if key not in self._built:
            if key not in self:
                raise KeyError(key)
            label = ", ".join(
                f"{k} {v}" for k, v in zip(("subject", "trial")[-len(key) :], key, strict=True)
            )
            rows = self._rows.get(key, np.zeros(0, int))
            if self.per_subject and key[1] in self._shared:
                rows = np.concatenate([self._shared[key[1]], rows])
            self._built[key] = self._layout(rows, f"{self.where}: {label}")
        return self._built[key]

    def __iter__(self) -> Iterator[tuple]:
        return iter(self._rows)

    def __len__(self) -> int:
        return len(self._rows)

    def _layout(self, rows: np.ndarray, where: str) -> Layout:
        g = self.table.iloc[np.sort(rows)]
        cfg = self.cfg
        kinds = g["kind"].to_numpy()
        path = g[kinds == "path"]
        walkway = None
        if len(path) or cfg.needs_walkway:
            walkway = _walkway(path, where)
        xy = g[["x", "y"]].to_numpy()
        segment = _filled(g, "x2")
        moving = _filled(g, "t")
        point = ~segment & ~moving
        keep = np.isin(kinds, cfg.object_kinds)
        objects = {k: xy[point & (kinds == k)] for k in cfg.object_kinds}
        segments = {
            k: np.stack([xy[sel], g[["x2", "y2"]].to_numpy()[sel]], axis=1)
            for k in cfg.object_kinds
            if (sel := segment & (kinds == k)).any()
        }
        tracks = {}
        for k in cfg.object_kinds:
            sel = moving & (kinds == k)
            if sel.any():
                tracks[k] = Tracks.from_samples(
                    g["id"].to_numpy()[sel], g["t"].to_numpy()[sel], xy[sel], where
                )
        groups: dict[str, str] = {}
        if "group" in g.columns and "id" in g.columns:
            named = keep & (g["id"].to_numpy() != "") & (g["group"].to_numpy() != "")
            pairs = pd.DataFrame(
                {"id": g["id"].to_numpy()[named], "g": g["group"].to_numpy()[named]}
            )
            clash = pairs.groupby("id")["g"].nunique()
            if (clash > 1).any():
                raise InputError(
                    f"{where}: object {clash.index[clash > 1][0]!r} is given two groups"
                )
            groups = dict(zip(pairs["id"], pairs["g"], strict=True))
        return Layout(walkway, objects, segments, tracks, groups)


def _filled(g: pd.DataFrame, column: str) -> np.ndarray:
    """Rows with a number in ``column`` (all False when the table has no such column)."""
    if column not in g.columns:
        return np.zeros(len(g), bool)
    return ~np.isnan(g[column].to_numpy(float))


def _walkway(path: pd.DataFrame, where: str) -> Walkway:
    """The walkway of one trial's ``path`` rows, checked."""
    if len(path) < 2:
        raise InputError(f"{where} needs at least two 'path' rows (the walkway centre line)")
    widths = path["width"].unique()
    if len(widths) != 1:
        raise InputError(f"{where} has path rows of different widths")
    pts = path[["x", "y"]].to_numpy()
    seg = np.diff(pts, axis=0)
    if np.any(np.hypot(*seg.T) == 0):
        raise InputError(f"{where} repeats a walkway centre-line point")
    with np.errstate(over="ignore", under="ignore"):
        seg2 = np.sum(seg**2, axis=1)  # what the walkway geometry divides by
    if not np.all(np.isfinite(seg2) & (seg2 > 0)):
        raise InputError(
            f"{where} has walkway centre-line points too close together or too "
            "far apart to measure (positions are in metres)"
        )
    return Walkway(pts, float(widths[0]))


def encode_study(
    trajectories: pd.DataFrame,
    layout: pd.DataFrame,
    config: WorldConfig | None = None,
    *,
    names: tuple[str, str] = ("trajectories", "layout"),
    smooth: float | None = None,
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
    smooth
        How dense recordings are encoded (see the module's description): ``None``, ``0``
        or the knot spacing in seconds.

    Returns
    -------
    steps : pandas.DataFrame
        ``subject, trial, step, action, s_<module>...``.
    report : EncodingReport
    """
    encoder = _TrialEncoder(layout, config, names, smooth)
    frames = [
        encoder.encode(subject, trial, g)
        for (subject, trial), g in trajectories.groupby(["subject", "trial"], sort=False)
    ]
    return pd.concat(frames, ignore_index=True), encoder.report


class _TrialEncoder:
    """Encodes one trial's validated samples at a time, checking them and keeping the report."""

    def __init__(
        self,
        layout: pd.DataFrame,
        config: WorldConfig | None,
        names: tuple[str, str],
        smooth: float | None = None,
    ) -> None:
        if smooth is not None and not (np.isfinite(smooth) and smooth >= 0):
            raise InputError(f"smooth must be 0 or a positive number of seconds, got {smooth}")
        self.smooth = smooth
        self.cfg = config or WorldConfig()
        self.layouts = layouts_from_table(layout, names[1], self.cfg)
        self.per_subject = "subject" in layout.columns
        self.names = names
        self.report = EncodingReport()
        self.columns = state_columns(self.cfg.module_names)

    def encode(self, subject: str, trial: str, g: pd.DataFrame) -> pd.DataFrame:
        """The steps of one trial (its samples ``g``, in file order)."""
        cfg, names, report = self.cfg, self.names, self.report
        where = f"{names[0]}: subject {subject}, trial {trial}"
        key = (subject, trial) if self.per_subject else (trial,)
        if key not in self.layouts:
            raise InputError(
                f"{names[1]}: no layout for "
                + (f"subject {subject}, trial {trial}" if self.per_subject else f"trial {trial}")
                + f" (needed by {names[0]})"
            )
        # NumPy rather than pandas per trial: long recordings have tens of thousands
        cols = {c: g[c].to_numpy() for c in ("t", "x", "y", "heading") if c in g.columns}
        if "t" in cols and not np.isnan(cols["t"]).any():
            order = np.argsort(cols["t"], kind="stable")
            cols = {c: v[order] for c, v in cols.items()}
        ok = ~(np.isnan(cols["x"]) | np.isnan(cols["y"]))
        if not ok.all():
            report.dropped_samples[(subject, trial)] = int((~ok).sum())
            cols = {c: v[ok] for c, v in cols.items()}
        if len(cols["x"]) < MIN_SAMPLES:
            raise InputError(
                f"{where} has {len(cols['x'])} usable samples; at least {MIN_SAMPLES} are needed"
            )
        xy = np.stack([cols["x"], cols["y"]], axis=1)
        with np.errstate(over="ignore", invalid="ignore"):
            length = float(np.hypot(*np.diff(xy, axis=0).T).sum())
        if not length <= MAX_STEPS * cfg.step_length:
            raise InputError(
                f"{where}: the path is {length:.3g} m long, more than {MAX_STEPS} model steps "
                "(positions must be in metres; check for a stray sample)"
            )
        if self.layouts[key].moves and not usable_times(cols.get("t")):
            raise InputError(
                f"{where}: objects of its layout move (rows with times), so its samples need "
                "times too: a 't' column with finite, strictly increasing times"
            )
        if cfg.speeds:
            enc = self._timed(cols, xy, key, where, subject)
        elif self._dense(cols, xy, where):
            enc = self._fitted((subject, trial), cols["t"], xy, key, where)
        else:
            enc = self._resampled(cols, xy, key, where, subject)
        df = pd.DataFrame(
            {
                "subject": subject,
                "trial": trial,
                "step": np.arange(len(enc.actions)),
                "action": enc.actions,
                **{c: enc.states[:, n] for n, c in enumerate(self.columns)},
            }
        )
        report.n_trials += 1
        report.n_steps += len(df)
        return df

    def _dense(self, cols: dict[str, np.ndarray], xy: np.ndarray, where: str) -> bool:
        """Whether a trial's steps are fitted to its samples rather than resampled."""
        if self.smooth == 0:
            return False
        t = cols.get("t")
        if self.smooth is not None:
            if not usable_times(t):
                raise InputError(
                    f"{where}: smooth = {self.smooth:g} s needs sample times: a 't' column "
                    "with finite, strictly increasing times"
                )
            return True
        return is_dense(t, xy, self.cfg.step_length)

    def _too_short(self, where: str) -> InputError:
        return InputError(
            f"{where} is shorter than two model steps ({2 * self.cfg.step_length:g} m of path)"
        )

    def _fitted(
        self, trial: tuple[str, str], t: np.ndarray, xy: np.ndarray, key: tuple, where: str
    ) -> EncodedTrial:
        """The steps of a dense recording, fitted (:func:`track_steps`)."""
        if path_steps(t, xy, self.cfg.step_length) < 2:
            raise self._too_short(where)
        ts = track_steps(t, xy, self.cfg, smooth=self.smooth or None)
        if len(ts.actions) < 1:
            raise self._too_short(where)
        self.report.fitted[trial] = (ts.sway, ts.sway_hz)
        p = ts.points
        return encode_steps(
            p[1:-1], ts.heading[:-1], ts.actions, p[2:], self.layouts[key], self.cfg,
            times=ts.t[1:-1], subject=trial[0],
        )  # fmt: skip

    def _timed(
        self, cols: dict[str, np.ndarray], xy: np.ndarray, key: tuple, where: str, subject: str
    ) -> EncodedTrial:
        """The steps of a recording in a world with speeds: one per ``step_seconds``."""
        cfg = self.cfg
        t = cols.get("t")
        if not usable_times(t):
            raise InputError(
                f"{where}: the world has speeds in its action set (steps of "
                f"{cfg.step_seconds:g} s), so its samples need times: a 't' column with "
                "finite, strictly increasing times"
            )
        h0 = _initial_heading(cols)
        if (t[-1] - t[0]) / cfg.step_seconds < 2 - (h0 is not None) - 1e-6:
            raise InputError(
                f"{where} lasts {t[-1] - t[0]:.3g} s, shorter than two model steps "
                f"({2 * cfg.step_seconds:g} s)"
            )
        return encode_timed(xy, t, self.layouts[key], cfg, initial_heading=h0, subject=subject)

    def _resampled(
        self, cols: dict[str, np.ndarray], xy: np.ndarray, key: tuple, where: str, subject: str
    ) -> EncodedTrial:
        """The steps of a sparse recording, resampled by arc length."""
        cfg = self.cfg
        h0 = _initial_heading(cols)
        # the steps encoding will give, checked first: with none it has nothing to index
        if len(resample_by_arc_length(xy, cfg.step_length)) - 1 - (h0 is None) < 1:
            raise self._too_short(where)
        layout = self.layouts[key]
        t = cols.get("t") if layout.moves else None
        return encode_trajectory(xy, layout, cfg, initial_heading=h0, t=t, subject=subject)


def _initial_heading(cols: dict[str, np.ndarray]) -> float | None:
    """The heading (rad) at a trial's first sample, where its ``heading`` column gives one."""
    if "heading" in cols and np.isfinite(cols["heading"][0]):
        return float(cols["heading"][0])
    return None


def _trials_in_chunks(chunks: Iterator[pd.DataFrame], where: str) -> Iterator[pd.DataFrame]:
    """The samples of one trial at a time from validated chunks of a trajectory file.

    A trial may straddle chunks: its rows are held back until a row of another trial (or the
    end of the file) shows that it is complete. Each trial's rows must be contiguous.
    """
    pending: pd.DataFrame | None = None
    finished: set[tuple[str, str]] = set()
    for chunk in chunks:
        if pending is not None:
            chunk = pd.concat([pending, chunk])
        subject, trial = chunk["subject"].to_numpy(), chunk["trial"].to_numpy()
        starts = np.flatnonzero(
            np.concatenate([[True], (subject[1:] != subject[:-1]) | (trial[1:] != trial[:-1])])
        )
        for i, j in itertools.pairwise(starts.tolist()):  # all but the last trial
            yield _checked_trial(chunk.iloc[i:j], finished, where)
        pending = chunk.iloc[starts[-1] :]
    if pending is not None:
        yield _checked_trial(pending, finished, where)


def _checked_trial(g: pd.DataFrame, finished: set[tuple[str, str]], where: str) -> pd.DataFrame:
    key = (g["subject"].iloc[0], g["trial"].iloc[0])
    if key in finished:
        from bayes_modirl.workflow.io import _line

        raise InputError(
            f"{where}, line {_line(g, 0)}: subject {key[0]}, trial {key[1]} continues after "
            "rows of other trials; reading in chunks needs each trial's rows together (sort "
            "the file by subject and trial, or read it whole)"
        )
    finished.add(key)
    return g


def _chunked(path: Path, chunk_rows: int | None) -> int | None:
    """Rows per chunk for a file (``None``: read whole)."""
    from bayes_modirl.workflow.io import CHUNK_BYTES, CHUNK_ROWS

    if chunk_rows is None:
        return CHUNK_ROWS if path.is_file() and path.stat().st_size > CHUNK_BYTES else None
    if chunk_rows < 0:
        raise InputError(f"chunk_rows must be 0 (read whole) or positive, got {chunk_rows}")
    return chunk_rows or None


def iter_encoded(
    trajectories: Path | str,
    layout: Path | str,
    config: WorldConfig | None = None,
    *,
    chunk_rows: int | None = None,
    smooth: float | None = None,
) -> tuple[Iterator[pd.DataFrame], EncodingReport]:
    """Encode ``trajectories.csv`` trial by trial, reading it in chunks of rows.

    Parameters
    ----------
    trajectories, layout
        The files.
    config
        World configuration (default :class:`WorldConfig()`).
    chunk_rows
        Rows read at a time; ``0`` reads the whole file at once; ``None`` (default) reads
        files above :data:`~bayes_modirl.workflow.io.CHUNK_BYTES` in chunks of
        :data:`~bayes_modirl.workflow.io.CHUNK_ROWS` rows and smaller files whole. Memory
        then stays at a chunk (plus one trial); the steps are those of :func:`encode_files`.
        In chunks, each trial's rows must be contiguous in the file.

    Returns
    -------
    steps : iterator of pandas.DataFrame
        One encoded trial at a time (``subject, trial, step, action, s_<module>...``).
    report : EncodingReport
        Complete once the iterator is exhausted.
    """
    from bayes_modirl.workflow.io import read_csv_chunks, read_layout, validate_trajectories

    trajectories = Path(trajectories)
    kinds = (config or WorldConfig()).object_kinds
    encoder = _TrialEncoder(
        read_layout(layout, kinds), config, (str(trajectories), str(layout)), smooth
    )
    rows = _chunked(trajectories, chunk_rows)
    chunks = (
        validate_trajectories(c, trajectories)
        for c in read_csv_chunks(trajectories, "trajectories", rows)
    )
    if rows is None:  # whole: the rows of a trial need not be contiguous
        whole = next(chunks)
        trials = (g for _, g in whole.groupby(["subject", "trial"], sort=False))
    else:
        trials = _trials_in_chunks(chunks, str(trajectories))
    steps = (encoder.encode(g["subject"].iloc[0], g["trial"].iloc[0], g) for g in trials)
    return steps, encoder.report


def encode_files(
    trajectories: Path | str,
    layout: Path | str,
    config: WorldConfig | None = None,
    *,
    chunk_rows: int | None = None,
    smooth: float | None = None,
) -> tuple[pd.DataFrame, EncodingReport]:
    """Read, validate and encode ``trajectories.csv`` and ``layout.csv``.

    ``chunk_rows`` and ``smooth`` are those of :func:`iter_encoded`; the steps are held in
    memory (use :func:`encode_to_csv` for recordings too long for that).
    """
    steps, report = iter_encoded(trajectories, layout, config, chunk_rows=chunk_rows, smooth=smooth)
    return pd.concat(list(steps), ignore_index=True), report


def encode_to_csv(
    trajectories: Path | str,
    layout: Path | str,
    out: Path | str,
    config: WorldConfig | None = None,
    *,
    chunk_rows: int | None = None,
    progress: bool | None = False,
    smooth: float | None = None,
) -> EncodingReport:
    """Encode ``trajectories.csv`` and ``layout.csv`` straight into a ``steps.csv``.

    The steps are written trial by trial into a temporary file that replaces ``out`` only
    when all are done, so memory stays bounded (see :func:`iter_encoded`) and an error
    leaves no partial file. The world is recorded beside them (``steps.world.toml``,
    :func:`~bayes_modirl.workflow.io.write_steps_world`), so a fit uses its Q-tables.

    Parameters
    ----------
    trajectories, layout
        The input files.
    out
        The ``steps.csv`` to write.
    config
        World configuration (default :class:`WorldConfig()`).
    chunk_rows
        See :func:`iter_encoded`.
    progress
        Show a progress bar of the steps written on stderr (``None``: when stderr is a
        terminal).
    smooth
        How dense recordings are encoded (see :func:`iter_encoded`).

    Returns
    -------
    EncodingReport
    """
    from tqdm.auto import tqdm

    from bayes_modirl.workflow.files import atomic_write
    from bayes_modirl.workflow.io import STEP_ID_COLUMNS, write_steps_world

    steps, report = iter_encoded(trajectories, layout, config, chunk_rows=chunk_rows, smooth=smooth)
    columns = [*STEP_ID_COLUMNS, *state_columns((config or WorldConfig()).module_names)]

    def write(path: Path) -> None:
        with (
            open(path, "w", newline="") as f,
            tqdm(
                desc="encoding",
                unit="step",
                disable=None if progress is None else not progress,
                file=sys.stderr,
            ) as bar,
        ):
            f.write(",".join(columns) + "\n")
            batch: list[pd.DataFrame] = []
            size = 0
            for trial in steps:
                batch.append(trial)
                size += len(trial)
                if size >= 100_000:
                    pd.concat(batch)[columns].to_csv(f, header=False, index=False)
                    bar.update(size)
                    batch, size = [], 0
            if batch:
                pd.concat(batch)[columns].to_csv(f, header=False, index=False)
                bar.update(size)

    atomic_write(out, write)
    write_steps_world(out, config or WorldConfig())
    return report
