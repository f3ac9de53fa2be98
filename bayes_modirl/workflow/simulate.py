"""Simulated studies: subjects walking trials in sampled layouts, as the package's CSV tables."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from bayes_modirl._version import __version__
from bayes_modirl.errors import InputError
from bayes_modirl.provenance import package_versions
from bayes_modirl.workflow.files import staged_folder, write_json
from bayes_modirl.workflow.io import state_columns, world_sidecar
from bayes_modirl.world.config import MODULES, WorldConfig
from bayes_modirl.world.layout import Layout, sample_layout
from bayes_modirl.world.qtables import QTables, load_qtables
from bayes_modirl.world.tracker import Tracker, record
from bayes_modirl.world.walker import Episodes, simulate
from bayes_modirl.world.worldfile import world_toml

Sequence_ = list[float] | tuple[float, ...] | np.ndarray

#: Seconds per step in the simulated ``t`` column (0.133 m at a walking speed of 1.33 m/s).
STEP_SECONDS = 0.1


def parse_weights(text: str | Sequence_, modules: tuple[str, ...] = MODULES) -> np.ndarray:
    """Parse module weights from ``"0.5,0.3,0.2"`` or ``"target=0.5,obstacle=0.3,walkway=0.2"``.

    Weights must be one per module, non-negative and sum to 1 (within 1e-6).

    Returns
    -------
    numpy.ndarray
        Shape (N,), in module order.
    """
    if isinstance(text, str):
        parts = [p.strip() for p in text.split(",") if p.strip()]
        if parts and all("=" in p for p in parts):
            named: dict[str, float] = {}
            for p in parts:
                k, v = (x.strip() for x in p.split("=", 1))
                if k not in modules:
                    raise InputError(
                        f"weights: unknown module {k!r} (expected {', '.join(modules)})"
                    )
                if k in named:
                    raise InputError(f"weights: module {k!r} given twice")
                named[k] = _number(v)
            missing = [m for m in modules if m not in named]
            if missing:
                raise InputError(f"weights: no weight given for {', '.join(missing)}")
            values = [named[m] for m in modules]
        elif any("=" in p for p in parts):
            raise InputError(f"weights: give all weights by name ({modules[0]}=...) or none")
        else:
            values = [_number(p) for p in parts]
    else:
        values = [float(v) for v in text]
    w = np.asarray(values, dtype=float)
    if w.shape != (len(modules),):
        raise InputError(
            f"weights: expected {len(modules)} values ({', '.join(modules)}), got {w.size}"
        )
    if np.any(w < 0):
        raise InputError(f"weights: must be non-negative, got {', '.join(f'{x:g}' for x in w)}")
    if abs(w.sum() - 1.0) > 1e-6:
        raise InputError(f"weights: must sum to 1, got {w.sum():g}")
    return w


def parse_numbers(text: str, what: str) -> np.ndarray:
    """Parse comma-separated finite numbers, e.g. an action bias ``"0,0,1.5,0,0"``, shape (K,)."""
    parts = [p.strip() for p in text.split(",")]
    if not parts or any(not p for p in parts):
        raise InputError(f"{what}: expected comma-separated numbers, got {text!r}")
    return np.array([_number(p, what) for p in parts])


def _number(v: str, what: str = "weights") -> float:
    try:
        x = float(v)
    except ValueError:
        raise InputError(f"{what}: {v!r} is not a number") from None
    if not np.isfinite(x):
        raise InputError(f"{what}: {v!r} is not a finite number")
    return x


@dataclass(frozen=True)
class Study:
    """A simulated study in the package's table formats.

    Attributes
    ----------
    trajectories
        One row per position sample: ``subject, trial, t, x, y, heading`` (T+1 per trial).
    layout
        One row per object: ``subject, trial, kind, x, y, radius, width``.
    steps
        Encoded steps: ``subject, trial, step, action, s_<module>...`` (T per trial).
    truth
        Weights, η, action bias, world configuration, seed and sizes (JSON-serialisable).
    episodes
        The raw simulation arrays.
    layouts
        The sampled layouts, in trial order (subject-major).
    """

    trajectories: pd.DataFrame
    layout: pd.DataFrame
    steps: pd.DataFrame
    truth: dict[str, Any]
    episodes: Episodes = field(repr=False)
    layouts: list[Layout] = field(repr=False)


def _walkers(
    weights: np.ndarray | Sequence_,
    eta: float | np.ndarray,
    n: int,
    cfg: WorldConfig,
    action_bias: np.ndarray | Sequence_ | None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """The ``n`` walkers' weights (n, N) and η (n,), checked, and their action bias, checked
    and centred to sum to zero (``None``: none)."""
    w = np.asarray(weights, float)
    w = np.broadcast_to(w, (n, len(cfg.modules))) if w.ndim == 1 else w
    for row in w:
        parse_weights(row, cfg.modules)  # validates
    eta_n = np.broadcast_to(np.asarray(eta, float), (n,))
    if np.any(~(eta_n > 0)):
        raise InputError(f"eta must be positive, got {eta}")
    if action_bias is None:
        return w, eta_n, None
    bias = np.asarray(action_bias, float)
    if bias.shape != (cfg.n_actions,) or not np.all(np.isfinite(bias)):
        raise InputError(
            f"action bias: expected {cfg.n_actions} finite numbers (one per action), "
            f"got {np.ravel(bias).tolist()}"
        )
    return w, eta_n, bias - bias.mean()


def _truth(
    cfg: WorldConfig,
    names: Sequence_,
    w: np.ndarray,
    eta: np.ndarray,
    bias: np.ndarray | None,
    seed: int,
    sizes: dict[str, Any],
) -> dict[str, Any]:
    """``truth.json`` of simulated walkers: walker ``i`` is ``names[i]``."""
    return {
        "synthetic": True,
        "modules": list(cfg.module_names),
        "weights": {
            str(s): dict(zip(cfg.module_names, map(float, w[i]), strict=True))
            for i, s in enumerate(names)
        },
        "eta": {str(s): float(eta[i]) for i, s in enumerate(names)},
        "action_bias": None if bias is None else bias.tolist(),
        **sizes,
        "seed": seed,
        "world": cfg.to_dict(),
        "qtables_key": cfg.key(),
        "bayes_modirl_version": __version__,
    }


def _walk_tables(
    ep: Episodes,
    subjects: np.ndarray,
    trials: np.ndarray,
    cfg: WorldConfig,
    start_time: np.ndarray | None = None,
    step_seconds: float = STEP_SECONDS,
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """``trajectories`` (one sample per step, with times and headings) and ``steps`` of
    simulated episodes, walker ``b`` labelled ``subjects[b]``, ``trials[b]``."""
    B, T = ep.actions.shape
    t0 = np.zeros(B) if start_time is None else np.asarray(start_time, float)
    traj = pd.DataFrame(
        {
            "subject": np.repeat(subjects, T + 1),
            "trial": np.repeat(trials, T + 1),
            "t": (t0[:, None] + np.arange(T + 1)[None] * step_seconds).ravel().round(6),
            "x": ep.xy[..., 0].ravel(),
            "y": ep.xy[..., 1].ravel(),
            "heading": ep.heading.ravel(),
        }
    )
    steps = pd.DataFrame(
        {
            "subject": np.repeat(subjects, T),
            "trial": np.repeat(trials, T),
            "step": np.tile(np.arange(T), B),
            "action": ep.actions.ravel(),
        }
    )
    for n, c in enumerate(state_columns(cfg.module_names)):
        steps[c] = ep.states[..., n].ravel()
    return traj, steps


def simulate_study(
    weights: np.ndarray | Sequence_,
    eta: float | np.ndarray = 30.0,
    *,
    n_subjects: int = 1,
    n_trials: int = 4,
    n_steps: int = 300,
    seed: int = 0,
    config: WorldConfig | None = None,
    qtables: QTables | None = None,
    action_bias: np.ndarray | Sequence_ | None = None,
) -> Study:
    """Simulate subjects walking ``n_trials`` fresh layouts each.

    Parameters
    ----------
    weights
        Module weights, shape (N,) shared by all subjects or (n_subjects, N).
    eta
        Inverse temperature, scalar or shape (n_subjects,).
    n_subjects, n_trials, n_steps
        Study size; every trial samples a new layout.
    seed
        Seed of the layouts and of the walker's choices: the same seed gives identical tables.
    config
        World configuration (default :class:`WorldConfig()`); ignored if ``qtables`` is given.
    qtables
        Unit Q-tables to act on (default: cached tables of ``config``).
    action_bias
        Intrinsic preference of each action in nats, added to the walker's logits, shape
        (A,) (default none); it is centred to sum to zero, the form the models infer.

    Returns
    -------
    Study
    """
    if n_subjects < 1 or n_trials < 1:
        raise InputError("subjects and trials must be at least 1")
    if n_steps < 1:
        raise InputError(f"steps must be at least 1, got {n_steps}")
    qtables = qtables or load_qtables(config or WorldConfig())
    cfg = qtables.config
    w, eta_s, bias = _walkers(weights, eta, n_subjects, cfg, action_bias)

    rng = np.random.default_rng(seed)
    layouts = [sample_layout(cfg, rng) for _ in range(n_subjects * n_trials)]
    subj_of = np.repeat(np.arange(n_subjects), n_trials)
    ep = simulate(layouts, w[subj_of], eta_s[subj_of], qtables, n_steps, rng, action_bias=bias)

    subj_label = np.array([f"S{i + 1:02d}" for i in range(n_subjects)])[subj_of]
    trial_label = np.tile(np.arange(1, n_trials + 1), n_subjects)
    # a world with speeds: its steps' own duration
    traj, steps = _walk_tables(
        ep, subj_label, trial_label, cfg, step_seconds=cfg.step_seconds or STEP_SECONDS
    )
    rows = []
    for b, lay in enumerate(layouts):
        base = {"subject": subj_label[b], "trial": trial_label[b]}
        for kind, pts in lay.objects.items():
            rows += [
                {**base, "kind": kind, "x": x, "y": y, "radius": cfg.contact_radius} for x, y in pts
            ]
        rows += [
            {**base, "kind": "path", "x": x, "y": y, "width": lay.walkway.width}
            for x, y in lay.walkway.points
        ]
    layout = pd.DataFrame(rows, columns=["subject", "trial", "kind", "x", "y", "radius", "width"])
    subjects = [f"S{i + 1:02d}" for i in range(n_subjects)]
    sizes = {"n_subjects": n_subjects, "n_trials": n_trials, "n_steps": n_steps}
    truth = _truth(cfg, subjects, w, eta_s, bias, seed, sizes)
    return Study(traj, layout, steps, truth, ep, layouts)


#: Steps each walker of :func:`simulate_in_crowd` takes by default (8 s at 0.4 s per step).
CROWD_STEPS = 20


def simulate_in_crowd(
    folder: Path | str,
    weights: np.ndarray | Sequence_,
    eta: float | np.ndarray = 30.0,
    *,
    walkers: int = 30,
    n_steps: int = CROWD_STEPS,
    seed: int = 0,
    qtables: QTables | None = None,
    action_bias: np.ndarray | Sequence_ | None = None,
) -> Study:
    """Simulated walkers with known weights in a recorded crowd, the others replayed.

    Each simulated walker takes the place of one recorded pedestrian (drawn among those
    recorded for at least ``n_steps`` intervals): it starts where and when that one was
    first seen, heading to its second sample, walks towards its destination, and sees the
    walls and every other pedestrian where the recording has them at each step (one step
    per sample interval). Its own recorded track is not in its scene.

    Parameters
    ----------
    folder
        A crowd as ``bayes-modirl import ewap`` writes it: ``trajectories.csv``,
        ``layout.csv`` and ``world.toml``.
    weights, eta, action_bias
        As for :func:`simulate_study` (weights (N,) or (walkers, N); η scalar or
        (walkers,)).
    walkers
        Simulated walkers.
    n_steps
        Steps each walks.
    seed
        Seed of which pedestrians are replaced and of the walkers' choices.
    qtables
        Unit Q-tables (default: those of the folder's ``world.toml``).

    Returns
    -------
    Study
        Subjects named as the pedestrians they replace; ``layout`` holds the recording's
        rows shared by every subject and the replaced pedestrians' own (their goals).
    """
    from bayes_modirl.workflow.encode import layouts_from_table
    from bayes_modirl.workflow.io import read_layout, read_trajectories
    from bayes_modirl.world.worldfile import read_world

    folder = Path(folder)
    cfg = qtables.config if qtables is not None else read_world(folder / "world.toml")
    qtables = qtables or load_qtables(cfg)
    traj = read_trajectories(folder / "trajectories.csv")
    table = read_layout(folder / "layout.csv", cfg.object_kinds)
    layouts = layouts_from_table(table, str(folder / "layout.csv"), cfg)
    per = {k: g.sort_values("t") for k, g in traj.groupby(["subject", "trial"], sort=False)}
    dt = float(np.median(np.concatenate([np.diff(g["t"].to_numpy()) for g in per.values()])))
    dt = round(dt, 6)  # (the recording's interval, as its text gives it)
    if cfg.speeds:  # a world with speeds: its steps' own duration
        dt = float(cfg.step_seconds)
    long = [k for k, g in per.items() if len(g) > n_steps]
    if len(long) < walkers:
        raise InputError(
            f"{folder}: {len(long)} pedestrians are recorded for {n_steps} intervals or "
            f"more; {walkers} walkers asked for (fewer walkers, or fewer steps)"
        )
    rng = np.random.default_rng(seed)
    chosen = [long[i] for i in sorted(rng.choice(len(long), size=walkers, replace=False))]
    first = np.array([per[k][["x", "y"]].to_numpy()[:2] for k in chosen])  # (B, 2, 2)
    d = first[:, 1] - first[:, 0]
    w, eta_b, bias = _walkers(weights, eta, walkers, cfg, action_bias)
    t0 = np.array([per[k]["t"].iloc[0] for k in chosen])
    ep = simulate(
        [layouts[k if layouts.per_subject else (k[1],)] for k in chosen], w, eta_b, qtables,
        n_steps, rng, start_xy=first[:, 0], start_heading=np.arctan2(d[:, 1], d[:, 0]),
        action_bias=bias, start_time=t0, step_seconds=dt, subjects=[k[0] for k in chosen],
    )  # fmt: skip
    names = np.array([k[0] for k in chosen])
    trials = np.array([k[1] for k in chosen])
    out_traj, steps = _walk_tables(ep, names, trials, cfg, t0, dt)
    own = table["subject"].isin(names) if "subject" in table.columns else False
    shared = (table["subject"] == "") if "subject" in table.columns else True
    sizes = {"n_subjects": walkers, "n_trials": 1, "n_steps": n_steps, "step_seconds": dt}
    truth = _truth(cfg, names, w, eta_b, bias, seed, {"crowd": str(folder), **sizes})
    layout_rows = table[shared | own].reset_index(drop=True)
    return Study(out_traj, layout_rows, steps, truth, ep, [layouts[k] for k in chosen])


def tracker_recording(
    study: Study, tracker: Tracker, seed: int = 0, step_seconds: float = STEP_SECONDS
) -> pd.DataFrame:
    """The study's walks as a head tracker records them.

    Each walk is sampled by :func:`~bayes_modirl.world.tracker.record`.

    Parameters
    ----------
    study
        A simulated study.
    tracker
        Sampling rate, gait sway, noise, timing jitter and lost samples.
    seed
        Seed of the recording's randomness (independent of the walks').
    step_seconds
        Duration of one model step (s): :data:`STEP_SECONDS` walks at 1.33 m/s with the
        default step; 0.2 s at 0.67 m/s, as people walk in the VR rooms of
        ``docs/real_recordings.md``.

    Returns
    -------
    pandas.DataFrame
        ``subject, trial, t, x, y`` (no heading: trackers give none), one row per sample.
    """
    rng = np.random.default_rng([seed, 7])
    keys = study.trajectories.groupby(["subject", "trial"], sort=False).size().index
    frames = []
    for b, (subject, trial) in enumerate(keys):
        t, xy = record(study.episodes.xy[b], step_seconds, tracker, rng)
        frames.append(
            pd.DataFrame(
                {"subject": subject, "trial": trial, "t": t.round(6), "x": xy[:, 0], "y": xy[:, 1]}
            )
        )
    return pd.concat(frames, ignore_index=True)


def write_study(study: Study, out: Path | str) -> list[Path]:
    """Write ``trajectories.csv``, ``layout.csv``, ``steps.csv`` and ``truth.json`` to ``out``.

    With them, ``steps.world.toml`` records the world the steps were encoded in (see
    :func:`~bayes_modirl.workflow.io.write_steps_world`). All are staged and moved into place
    only once every file is complete. ``truth.json`` also records the versions of the package
    and its libraries.

    Returns
    -------
    list of pathlib.Path
        The written files.
    """
    out = Path(out)
    names = ["trajectories.csv", "layout.csv", "steps.csv", "truth.json"]
    world = world_sidecar(names[2])
    with staged_folder(out) as stage:
        study.trajectories.to_csv(stage / names[0], index=False, float_format="%.6f")
        study.layout.to_csv(stage / names[1], index=False, float_format="%.6f")
        study.steps.to_csv(stage / names[2], index=False)
        write_json(stage / names[3], {**study.truth, "versions": package_versions()})
        (stage / world).write_text(world_toml(WorldConfig.from_dict(study.truth["world"])))
    names.insert(3, str(world))
    return [out / n for n in names]


def read_truth(path: Path | str) -> dict[str, Any]:
    """Read a ``truth.json`` written by :func:`write_study`."""
    try:
        return json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise InputError(f"{path}: cannot read truth file ({e})") from None
