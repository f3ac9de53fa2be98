"""Fitting sparse recordings without encoding them: the files read, the walkers fitted.

:func:`fit_sparse` takes raw trajectories and layouts (tables or CSV paths) of recordings
that sample less often than the walker steps (a few Hz), and fits the module weights, η and
optionally the action bias with a likelihood that sums over the actions between two samples
instead of inventing them (``docs/real_recordings.md``, "Sparse recordings"). This module
reads and checks the files (:func:`sparse_trials`), hands each walker's trials to the
estimator (:func:`~bayes_modirl.inference.sparse_fit.fit_walker`) through the world's
candidate sequences (:class:`~bayes_modirl.world.sparse.WorldCandidates`), here or on a
cluster, with checkpoints, and returns a :class:`~bayes_modirl.workflow.fit.StudyFit`.

By default (``position="hidden"``) the walker's body position and the head's gait sway are
hidden states and each sample a noisy measurement of them
(:mod:`bayes_modirl.inference.tracking`): one gait frequency per walker is found by
likelihood, the body path is filtered, the candidate sequences are walked between its
filtered positions, and the tracker noise is inferred. With ``position="sample"`` every
interval starts at its recorded sample instead (:mod:`bayes_modirl.inference.latent`); its
emission's spread ``sigma`` holds the sway (:data:`SIGMA`, 3.5 cm), or ``sway=True``
estimates each trial's sway as a sinusoid and takes it off the samples. The estimator's
steps (step counts, lattice offsets, speed, gait, the reach check, the posterior) are
described in :mod:`bayes_modirl.inference.sparse_fit`.

The result
----------
``method`` is ``"sparse-<method>"``; one :class:`~bayes_modirl.workflow.fit.SubjectFit` per
subject fitted, whose ``summary`` has the fit schema's ``n_steps`` (model steps),
``weights``, ``eta`` (``mean``, ``sd``, ``hdi_low``, ``hdi_high``), ``beta``,
``action_bias`` (or ``None``), ``fit_quality`` (in-sample log scores per sample interval of
the model, the action bias alone and uniform actions:
:func:`~bayes_modirl.inference.sparse_result.sparse_quality`) and ``diagnostics`` (NUTS's
R-hat, ESS and divergences, else ``None``; ``warnings``: what the fit noticed, such as a
few unreached intervals, the Laplace approximation moved to the posterior mode or the
sampler's problems, each also issued as a Python warning), and its own fields:
``n_intervals``, ``sigma``, ``log_likelihood`` (at the estimate), ``step_ratio`` (the model
steps over the smoothed paths' length in steps, when profiled; else ``None``),
``speed_m_s`` (the model steps' length over the recording's time), ``position``,
``gait_hz`` (``"hidden"``; else ``None``), ``trials`` (``trial``, ``n_steps``, the
lattice's ``offset_deg`` (the most probable), with the body hidden and the offsets
estimated ``offsets_deg`` and ``offset_probability`` (the offsets summed over in the final
fit and their posterior probabilities at the estimate; else ``None``), the sinusoidal sway
found with ``sway``, and with the body hidden ``unreached``, the share of its intervals
that no sequence of the world's actions reaches,
:data:`~bayes_modirl.inference.sparse_reach.REACH_SD`); and its ``datatree``
(:func:`~bayes_modirl.inference.sparse_result.sparse_datatree`). A subject that could not
be fitted is in ``not_fitted`` with ``subject``, ``error`` (why, and what would help) and
``seconds``, and the others are fitted.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from bayes_modirl.errors import FitError, InputError
from bayes_modirl.inference.nuts_core import NutsSettings
from bayes_modirl.inference.sparse_fit import (
    SIGMA,
    SPARSE_NUTS,
    SparseSettings,
    fit_walker,
    walker_datatree,
)
from bayes_modirl.inference.sparse_reach import (
    UnexplainedTrials,
)
from bayes_modirl.inference.sparse_result import SPARSE_FIELDS, summarize_sparse
from bayes_modirl.inference.sparse_trial import SparseTrial
from bayes_modirl.inference.summary import DEFAULT_CI_PROB
from bayes_modirl.workflow.encode import layouts_from_table
from bayes_modirl.workflow.fit import StudyFit, SubjectFit, _with_world, map_subjects
from bayes_modirl.workflow.io import read_layout, read_trajectories
from bayes_modirl.world.config import WorldConfig
from bayes_modirl.world.kinematics import path_steps
from bayes_modirl.world.qtables import QTables, load_qtables
from bayes_modirl.world.sparse import WorldCandidates

__all__ = [
    "MIN_SAMPLES",
    "SIGMA",
    "SPARSE_OPTIONS",
    "WALKER_FIELDS",
    "cohort_study",
    "fit_sparse",
    "sparse_hierarchical",
    "sparse_trials",
]

#: Fewest samples (with a position) per trial: two intervals.
MIN_SAMPLES = 3

SPARSE_OPTIONS: dict[str, Any] = {
    "sigma": None,
    "sway": SparseSettings.sway,
    "alpha": SparseSettings.alpha,
    "draws": None,
    "warmup": None,
    "chains": None,
    "offsets": None,
    "n_steps": None,
    "profile_steps": True,
    "groups": None,
    "population": "logistic-normal",
    "checkpoint": None,
    "client": None,
}
"""The options of :func:`fit_sparse` and their defaults:

- ``checkpoint``: a folder in which each walker's fit is written as soon as it
  finishes (as :func:`~bayes_modirl.workflow.fit.fit` does with ``by_subject``):
  walkers found there are read back, not fitted again. ``bayes-modirl fit-sparse
  --out DIR`` uses ``DIR``;
- ``client``: fit the walkers on the workers of this Dask client
  (``distributed.Client``; see :mod:`bayes_modirl.workflow.cluster`); the results
  are those of a fit here;
- ``groups`` (hierarchical): each walker's group, a mapping or a CSV with columns
  ``subject, group`` (:func:`~bayes_modirl.workflow.fit.read_groups`); one
  population per group, contrasts against the first; default one group;
- ``population`` (hierarchical): ``"logistic-normal"`` (default) or
  ``"dirichlet"``;
- ``sigma``: ``None`` (default): the tracker noise inferred (LogNormal prior
  around 2 cm) with ``position="hidden"``; the spread of a recorded position about
  the walker's fixed at :data:`SIGMA` (3.5 cm: a head tracker's gait sway and
  noise) with ``position="sample"``. A number fixes it (m); ``(along, across)``
  the path gives its two spreads (``"sample"`` only); ``"infer"`` infers an
  isotropic one;
- ``sway``: with ``position="sample"``, estimate each trial's gait sway by maximum
  likelihood (:func:`~bayes_modirl.inference.sparse_profiles.estimate_sway`) and
  take it off the samples first (again at the profiled step count); then give a
  smaller ``sigma`` or ``"infer"`` (default ``False``);
- ``alpha``: the Dirichlet concentration of the weights' prior (default 1);
- ``draws``, ``warmup``, ``chains``: NUTS settings (default 500, 500, 2;
  ``"laplace"``: ``draws × chains`` draws); with ``hierarchical``, the
  population's sampler (default 1,000, 1,000, 4:
  :data:`~bayes_modirl.inference.hierarchical.COHORT_NUTS`);
- ``offsets``: the heading lattice's offset (rad) of every trial in file order,
  when known (a simulated walker's initial heading); ``None``: estimated;
- ``n_steps``: the model steps of every trial in file order, when known (a
  simulated walk's); ``None``: a ratio times the smoothed path's length in steps
  (see ``profile_steps``). The weights are sensitive to it
  (docs/real_recordings.md);
- ``profile_steps``: choose that ratio, one for all of a walker's trials (its
  walking speed), as the most likely of
  :data:`~bayes_modirl.inference.sparse_profiles.STEP_RATIOS` at the
  maximum-likelihood estimate (twice, with the offsets; default ``True``).
  ``False``: 1, as many steps as the smoothed path has step lengths, which is
  2-3 % short for the simulated walkers.
"""


def sparse_trials(
    trajectories: pd.DataFrame | str | Path,
    layout: pd.DataFrame | str | Path,
    cfg: WorldConfig,
) -> list[SparseTrial]:
    """The trials of a recording, validated, in file order.

    Raises
    ------
    InputError
        A trial without usable sample times (the first row whose time is missing or not
        after the previous sample's is named), with fewer than :data:`MIN_SAMPLES` samples,
        or without a layout; a layout with no object of a kind the world's modules look at.
    """
    where = str(trajectories) if not isinstance(trajectories, pd.DataFrame) else "trajectories"
    traj = (
        trajectories if isinstance(trajectories, pd.DataFrame) else read_trajectories(trajectories)
    )
    lay_where = str(layout) if not isinstance(layout, pd.DataFrame) else "layout"
    lay = layout if isinstance(layout, pd.DataFrame) else read_layout(layout, cfg.object_kinds)
    for module in cfg.modules:
        kind = getattr(module, "objects", None)
        if kind and not (lay["kind"] == kind).any():
            raise InputError(
                f"{lay_where}: no object of kind {kind!r}, which module {module.name!r} looks "
                f"at (expected rows with kind = {kind} in some trial)"
            )
    layouts = layouts_from_table(lay, lay_where, cfg)
    per_subject = "subject" in lay.columns
    trials = []
    for (subject, trial), g in traj.groupby(["subject", "trial"], sort=False):
        g = g.dropna(subset=["x", "y"])
        name = f"{where}: subject {subject}, trial {trial}"
        if "t" not in g.columns:
            raise InputError(f"{where}: sparse fitting needs a 't' column of sample times")
        t = g["t"].to_numpy(float)
        _check_times(t, g.index.to_numpy(), name)
        if len(g) < MIN_SAMPLES:
            raise InputError(
                f"{name}: {len(g)} samples with a position; a sparse fit needs at least "
                f"{MIN_SAMPLES} per trial"
            )
        key = (str(subject), str(trial)) if per_subject else (str(trial),)
        match = [k for k in layouts if tuple(map(str, k)) == key]
        if not match:
            raise InputError(f"{lay_where}: no layout for subject {subject}, trial {trial}")
        xy = g[["x", "y"]].to_numpy(float)
        steps = path_steps(t, xy, cfg.step_length)
        trials.append(SparseTrial.new(str(subject), str(trial), t, xy, layouts[match[0]], steps))
    if not trials:
        raise InputError(f"{where}: no trials")
    return trials


def _check_times(t: np.ndarray, rows: np.ndarray, name: str) -> None:
    """Raise naming the first sample (its line in the file: the row index + 2) whose time is
    missing or not after the previous one's."""
    bad = ~np.isfinite(t)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise InputError(f"{name}, line {rows[i] + 2}: no time 't' for a sample with a position")
    back = np.flatnonzero(np.diff(t) <= 0)
    if len(back):
        i = int(back[0]) + 1
        raise InputError(
            f"{name}, line {rows[i] + 2}: time {t[i]:g} s is not after the previous sample's "
            f"({t[i - 1]:g} s); sparse fitting needs increasing times in file order"
        )


def fit_sparse(
    trajectories: pd.DataFrame | str | Path,
    layout: pd.DataFrame | str | Path,
    *,
    method: str = "laplace",
    position: str = "hidden",
    world: WorldConfig | None = None,
    qtables: QTables | None = None,
    action_bias: bool = True,
    seed: int = 0,
    hierarchical: bool = False,
    progress: bool = False,
    **options: Any,
) -> StudyFit:
    """Fit sparse recordings, one fit per subject (or a hierarchical model over them), with
    the decisions between samples summed out.

    Parameters
    ----------
    trajectories, layout
        Tables (or CSV paths) in the package's formats; ``trajectories`` needs ``t``. Each
        subject's trials are fitted together.
    method
        ``"laplace"`` (draws from the Laplace approximation at the maximum-likelihood
        estimate: seconds; the default), ``"nuts"`` (the posterior by NUTS: tens of minutes
        per subject with ``position="hidden"``) or ``"mle"`` (the estimate alone).
    position
        ``"hidden"`` (default): the walker's body position and the head's gait sway are
        hidden states, the samples noisy measurements of them
        (:mod:`bayes_modirl.inference.tracking`), with one gait frequency per walker found
        by likelihood (:func:`~bayes_modirl.inference.sparse_profiles.gait_frequency`).
        ``"sample"``: every interval starts at its recorded sample
        (:mod:`bayes_modirl.inference.latent`), the sway absorbed by ``sigma`` or
        estimated as a sinusoid (``sway``).
    world, qtables
        World configuration and its unit Q-tables (default: the package's world).
    action_bias
        Whether to fit intrinsic action preferences (zero-sum normal, scale 1 nat).
    seed
        Seed of the draws (NUTS or Laplace).
    hierarchical
        Fit the population model of ``fit(..., hierarchical=True)`` over the walkers
        (:mod:`bayes_modirl.inference.sparse_cohort`): each walker is fitted alone first
        (``method="laplace"``, its nuisances its own), then its likelihood of the weights,
        η and bias in its Laplace form enters the population model, sampled by NUTS. The
        result's method is ``"sparse-hierarchical"``, one view per walker and one per
        group's population, as with ``fit``; each walker's own sparse fields (gait,
        speed, trials, fit quality, held-out quality) come from its own fit.
    progress
        A bar over the walkers on stderr (the stages of each walker's fit in this process).
    **options
        The estimator's settings, each described at :data:`SPARSE_OPTIONS` (any other
        name is an error).

    Returns
    -------
    StudyFit
        See the module docstring.

    Raises
    ------
    FitError
        When no subject could be fitted (each one's reason in the message).
    """
    o = _options(options, hierarchical)
    offsets, n_steps, client = o["offsets"], o["n_steps"], o["client"]
    given = {k: o[k] for k in ("warmup", "draws", "chains") if o[k] is not None}
    settings = _settings(
        method, position, o["sigma"], o["sway"], action_bias=action_bias, alpha=o["alpha"],
        sampler=SPARSE_NUTS if hierarchical else dataclasses.replace(SPARSE_NUTS, **given),
        seed=seed, progress=progress and client is None, estimate_offsets=offsets is None,
        estimate_steps=o["profile_steps"] and n_steps is None, hierarchical=hierarchical,
    )  # fmt: skip
    cfg = world or WorldConfig()
    q = qtables or load_qtables(cfg)
    trials = _given(sparse_trials(trajectories, layout, cfg), offsets, n_steps)
    subjects = list(dict.fromkeys(tr.subject for tr in trials))
    units = {i: ([tr for tr in trials if tr.subject == s],) for i, s in enumerate(subjects)}
    hashed = dataclasses.replace(settings, progress=False)
    found = map_subjects(
        _fit_unit,
        units,
        subjects,
        {
            **dataclasses.asdict(hashed),
            "world": cfg.key(),
            "qtables": q.solver,
            **({"cohort": True} if hierarchical else {}),
        },
        shared=(settings, WorldCandidates(cfg, q), hierarchical),
        checkpoint=o["checkpoint"],
        client=client,
        desc=f"fitting (sparse-{method})",
        progress=progress and client is not None,
        arrays=_unit_arrays,
    )
    study = _study(found, f"sparse-{method}", seed, q)
    if not hierarchical:
        return study
    from bayes_modirl.inference.hierarchical import COHORT_NUTS

    return _with_world(
        sparse_hierarchical(
            study, groups=o["groups"], population=o["population"], seed=seed,
            sampler=dataclasses.replace(COHORT_NUTS, **given), progress=progress,
        ),
        q,
    )  # fmt: skip


def _options(options: dict[str, Any], hierarchical: bool) -> dict[str, Any]:
    """:func:`fit_sparse`'s options with their defaults, checked."""
    unknown = sorted(options.keys() - SPARSE_OPTIONS.keys())
    if unknown:
        raise InputError(
            f"fit_sparse: unknown option(s) {', '.join(unknown)}; the options are "
            f"{', '.join(SPARSE_OPTIONS)}"
        )
    if not hierarchical:
        for name in ("groups", "population"):
            if options.get(name) is not None:
                raise InputError(f"{name} apply to hierarchical fits (hierarchical=True)")
    return {**SPARSE_OPTIONS, **options}


def sparse_hierarchical(
    walkers: StudyFit,
    *,
    groups: Any = None,
    population: str = "logistic-normal",
    sampler: NutsSettings | None = None,
    seed: int = 0,
    progress: bool = False,
) -> StudyFit:
    """The population model over walkers fitted alone
    (:func:`~bayes_modirl.inference.sparse_cohort.run_sparse_hierarchical`): one view per
    walker (its weights, η and bias under the population model, with its own fit's sparse
    fields) and one per group's population.

    Parameters
    ----------
    walkers
        A sparse by-subject fit whose walkers' DataTrees hold their Laplace form
        (``fit_sparse(..., hierarchical=True)`` makes one).
    groups, population, sampler, seed, progress
        As for :func:`fit_sparse` (``sampler`` default
        :data:`~bayes_modirl.inference.hierarchical.COHORT_NUTS`).
    """
    from bayes_modirl.inference.cohort import Laplace
    from bayes_modirl.inference.hierarchical import COHORT_NUTS, CohortDesign, CohortModel
    from bayes_modirl.inference.sparse_cohort import run_sparse_hierarchical
    from bayes_modirl.workflow.fit import group_codes, read_groups

    start = time.perf_counter()
    fits = walkers.fits
    subjects = [f.subject for f in fits]
    labels, group = group_codes(subjects, None if groups is None else read_groups(groups))
    laplace = [f.datatree["cohort_laplace"].dataset for f in fits]
    bias = fits[0].summary["action_bias"] is not None
    dt = run_sparse_hierarchical(
        Laplace(
            np.stack([d["loc"].values for d in laplace]),
            np.stack([d["cov"].values for d in laplace]),
        ),
        n_actions=len(fits[0].summary["action_bias"]["mean"]) if bias else 1,
        n_steps=np.array([f.summary["n_steps"] for f in fits]),
        design=CohortDesign(group=group, subjects=subjects, groups=labels, modules=walkers.modules),
        model=CohortModel(population=population, action_bias=bias),
        sampler=sampler or COHORT_NUTS,
        seed=seed,
        progress=progress,
    )
    dt.attrs["walkers"] = json.dumps(
        {
            f.subject: {
                **{k: f.summary[k] for k in WALKER_FIELDS if k in f.summary},
                "warnings": f.summary["diagnostics"]["warnings"],
            }
            for f in fits
        }
    )
    out = cohort_study(dt, ci_prob=DEFAULT_CI_PROB, seconds=time.perf_counter() - start)
    return dataclasses.replace(out, not_fitted=list(walkers.not_fitted))


def _study(found: list[Any], method: str, seed: int, q: QTables) -> StudyFit:
    """The walkers' fits as a :class:`StudyFit`, the failed ones in ``not_fitted``; each
    failure and each fit's warnings issued as Python warnings."""
    fits = [f for f in found if not isinstance(f, dict)]
    failed = [f for f in found if isinstance(f, dict)]
    if not fits:
        raise FitError("no subject could be fitted: " + " | ".join(
            f"subject {f['subject']}: {f['error']}" for f in failed
        ))  # fmt: skip
    for f in failed:
        warnings.warn(f"subject {f['subject']} not fitted: {f['error']}", stacklevel=3)
    for f in fits:
        for note in f.summary["diagnostics"]["warnings"]:
            warnings.warn(f"subject {f.subject}: {note}", stacklevel=3)
    result = StudyFit(method, tuple(q.modules), fits, seed=seed, not_fitted=failed)
    return _with_world(result, q)


#: A walker's own fields that its view in a hierarchical fit keeps (see the module docstring).
WALKER_FIELDS = (*SPARSE_FIELDS, "fit_quality")


def cohort_study(dt: Any, *, ci_prob: float, seconds: float | None = None) -> StudyFit:
    """A sparse cohort's DataTree as a :class:`StudyFit` (also for ``load_fit``): each
    walker's view (:func:`~bayes_modirl.inference.hierarchical.subject_view`) summarised,
    with its own fit's fields (:data:`WALKER_FIELDS`, from the tree's ``walkers``
    attribute) and its own fit's warnings after the population sampler's, each group's
    population, and the group contrasts."""
    from bayes_modirl.inference import summarize, summarize_contrasts
    from bayes_modirl.inference.diagnostics import warn_sampler_problems
    from bayes_modirl.inference.hierarchical import cohort_views

    walkers = json.loads(dt.attrs["walkers"])
    took = float(dt.attrs.get("seconds", 0.0)) if seconds is None else seconds
    dt.attrs["seconds"] = took
    fits = []
    for name, view in cohort_views(dt).items():
        summary = summarize(view, ci_prob=ci_prob, warn=False)
        own = walkers.get(name)
        if own is not None:  # a walker: its own fit's fields and warnings
            summary.update({k: v for k, v in own.items() if k != "warnings"})
            summary["diagnostics"]["warnings"] += [f"own fit: {w}" for w in own["warnings"]]
        fits.append(SubjectFit(name, summary, took))
    if seconds is not None:  # a new fit: the sampler's problems once
        warn_sampler_problems(
            list(dict.fromkeys(w for f in fits[len(walkers):] for w in
                               f.summary["diagnostics"]["warnings"])),
            stacklevel=4,
        )  # fmt: skip
    modules = tuple(str(m) for m in dt.attrs["modules"])
    return StudyFit(
        "sparse-hierarchical",
        modules,
        fits,
        dt,
        contrasts=summarize_contrasts(dt, ci_prob=ci_prob),
    )


def _settings(method: str, position: str, sigma: Any, sway: bool, **rest: Any) -> SparseSettings:
    """The fit's settings, checked: the estimator, the position model and the noise."""
    from bayes_modirl.inference.estimators import check_estimator

    hierarchical = rest.pop("hierarchical", False)
    check_estimator(method, sparse=True, action_bias=rest["action_bias"], hierarchical=hierarchical)
    if position not in ("hidden", "sample"):
        raise InputError(f"position must be 'hidden' or 'sample', got {position!r}")
    hidden = position == "hidden"
    if isinstance(sigma, str) and sigma != "infer":
        raise InputError(f"sigma must be a number, two numbers, 'infer' or None, got {sigma!r}")
    if hidden and (sway or np.ndim(sigma) != 0):
        raise InputError(
            "position='hidden' models the gait sway itself and takes one isotropic sigma "
            "(the tracker noise); sway=True and (along, across) need position='sample'"
        )
    if sigma == "infer":
        sigma = None
    elif sigma is None and not hidden:
        sigma = SIGMA
    if np.ndim(sigma) == 1:
        sigma = tuple(float(v) for v in sigma)
    return SparseSettings(method=method, sigma=sigma, sway=sway, hidden=hidden, **rest)


def _given(
    trials: list[SparseTrial], offsets: list[float] | None, n_steps: list[int] | None
) -> list[SparseTrial]:
    """The trials with the lattice offsets and step counts given, where given."""
    for name, given in (("offsets", offsets), ("n_steps", n_steps)):
        if given is not None and len(given) != len(trials):
            raise InputError(f"{name}: {len(given)} given for {len(trials)} trials")
    if offsets is not None:
        trials = [
            dataclasses.replace(tr, offset=float(o)) for tr, o in zip(trials, offsets, strict=True)
        ]
    if n_steps is not None:
        trials = [
            dataclasses.replace(tr, n_steps=int(n)) for tr, n in zip(trials, n_steps, strict=True)
        ]
    return trials


def _unit_arrays(unit: tuple[list[SparseTrial]]) -> tuple[np.ndarray, ...]:
    """What a walker's checkpoint name hashes: its trials' samples, counts and offsets."""
    (trials,) = unit
    return tuple(np.concatenate([tr.t, tr.xy.ravel(), [tr.n_steps, tr.offset]]) for tr in trials)


def _fit_unit(
    settings: SparseSettings, world: WorldCandidates, cohort: bool, trials: list[SparseTrial]
) -> SubjectFit | dict[str, Any]:
    """One walker of :func:`fit_sparse`: its fit, or ``{"subject", "error", "seconds"}``
    when it cannot be fitted (the error saying why and what would help). With ``cohort``
    its DataTree also holds its likelihood's Laplace form, ``cohort_laplace`` (``loc``
    (coordinate), ``cov`` (coordinate, coordinate_);
    :func:`~bayes_modirl.inference.sparse_cohort.walker_laplace`)."""
    import xarray as xr

    from bayes_modirl.inference.compilation import release_compiled_programs
    from bayes_modirl.inference.sparse_cohort import walker_laplace

    start = time.perf_counter()
    try:
        fit = fit_walker(trials, world, settings)
        tree = walker_datatree(fit, world, settings)
        if cohort:
            loc, cov = walker_laplace(
                fit.arrays, fit.estimate, action_bias=settings.action_bias, sigma=settings.sigma
            )
            tree["cohort_laplace"] = xr.Dataset(
                {"loc": ("coordinate", loc), "cov": (("coordinate", "coordinate_"), cov)}
            )
        summary = summarize_sparse(tree, ci_prob=DEFAULT_CI_PROB, warn=False)
        return SubjectFit(trials[0].subject, summary, time.perf_counter() - start, tree)
    except FitError as e:
        reason = _advice(e, world.cfg) if isinstance(e, UnexplainedTrials) else str(e)
        if settings.progress:
            print(
                f"  subject {trials[0].subject}: not fitted: {reason}", file=sys.stderr, flush=True
            )
        return {
            "subject": trials[0].subject,
            "error": reason,
            "seconds": time.perf_counter() - start,
        }
    finally:
        # each fit compiles dozens of programs, most of them the next walker's too; XLA's
        # CPU compiler runs out of memory mappings when a process keeps thousands
        release_compiled_programs()


def _chords(tr: SparseTrial) -> np.ndarray:
    """The distance (m) between the trial's consecutive recorded samples, shape (J,)."""
    return np.hypot(*np.diff(tr.raw_xy, axis=0).T)


def _advice(e: UnexplainedTrials, cfg: WorldConfig) -> str:
    """The message of a walker whose trials the world's actions cannot explain: which
    trials, how far off (:meth:`UnexplainedTrials.facts`), and what would explain them (the
    walker's speed changing where the samples move much less or much more than the
    model's steps; else larger turns; else the step count)."""
    from bayes_modirl.workflow.check import step_turns, suggest_turns

    bad, trials = e.bad, e.trials
    ratios = [_chords(tr)[r.unreached] for tr, r in bad]
    typical_chord = np.median(np.concatenate([_chords(t) for t in trials]))
    moved = np.median(np.concatenate(ratios)) / typical_chord if ratios else 1.0
    largest = float(np.max(np.abs(cfg.turns_deg)))
    if not 0.5 <= moved <= 1.5:
        help_ = (
            f"in those intervals the samples move {moved:.2g} × as far as in the walker's "
            "typical interval: the walker stops or changes speed there, which the model's "
            "steps (equal in time, one speed per walker) cannot follow; split the trial "
            "where the speed changes"
        )
    else:
        spacing = float(np.median(_chords(bad[0][0])))
        turns = np.concatenate([step_turns(tr.raw_xy, spacing) for tr, _ in bad])
        q95 = float(np.quantile(np.abs(turns), 0.95)) if turns.size else 0.0
        help_ = (
            f"the heading changes between samples reach ±{q95:.3g}° (95 %) against the "
            f"largest turn of {largest:g}°"
        )
        suggestion = suggest_turns(turns, cfg, factor=1.0)
        if suggestion is not None and max(suggestion[0]) > largest:
            listed = ", ".join(f"{t:g}" for t in suggestion[0])
            help_ += (
                f": larger turns would explain them, e.g. a world file with turns_deg = "
                f"[{listed}] (bayes-modirl world --out world.toml, edit, then --world "
                "world.toml)"
            )
        else:
            steps = ", ".join(f"{tr.n_steps} for trial {tr.trial}" for tr, _ in bad)
            speed = sum(t.n_steps for t in trials) * cfg.step_length
            speed /= sum(float(t.t[-1] - t.t[0]) for t in trials)
            help_ += (
                f": the turns reach them, the step count may not (the walker's speed came "
                f"out at {speed:.2g} m/s: {steps} model steps; short recordings fix it "
                "poorly): give the counts when known (n_steps=) or record longer trials"
            )
    return e.facts() + f". {help_[0].upper()}{help_[1:]}; or leave these trials out."
