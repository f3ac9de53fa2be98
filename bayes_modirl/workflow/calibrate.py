r"""Simulation-based calibration of the package's samplers: ``bayes-modirl calibrate``.

For each sampler, repeatedly: draw parameters from the prior, simulate actions from the
model's likelihood, fit, and record the rank of each true parameter among thinned posterior
draws (Talts et al. 2018; statistics in :mod:`bayes_modirl.inference.sbc`). Calibrated
inference gives uniform ranks; the tests and plots check that.

Design
------
The states are fixed and only the actions are simulated: the feature tensor ``F`` comes from
a walk simulated once in the default world (a cohort of walks for the hierarchical model), and
each simulation samples one action per step from the joint softmax of
``eta * sum_n w_n F[t, n, :]``. Conditionally on the states, that *is* the model's data
distribution, so the calibration is exact, and every fit has the same array shapes: one
compiled sampler serves all simulations of a sampler.

Samplers (:data:`SAMPLERS`):

``nuts``
    NUTS on the single-subject model, eta fixed at :attr:`CalibrationSettings.eta`;
    prior draws ``w ~ Dirichlet(alpha)`` (NumPy, independent of the model code).
``nuts-eta-free``
    The same with eta free, ``eta ~ LogNormal(log 10, 1.5)`` (the package's prior).
``gridwalk``
    Gridwalk (neighbour proposal) on the delta-grid with eta fixed; prior draws from the
    grid prior (Dirichlet, then multinomial rounding: the Dirichlet-multinomial law of
    :mod:`~bayes_modirl.inference.gridwalk`). Ties between the discrete draws and the truth
    are broken at random.
``hierarchical``
    NUTS on the logistic-normal hierarchical model of a small cohort, eta fixed; prior draws
    from the model itself (:class:`numpyro.infer.Predictive`). Ranked: the population
    weights, the population spreads ``sigma`` and the first subject's weights.
``nuts-gamma-free``
    NUTS with every module's discount factor free, eta fixed; prior draws
    ``w ~ Dirichlet(alpha)`` and ``gamma_n ~ Uniform(0.5, 0.99)`` (NumPy), the features of
    the walk's module states taken from the Q-tables' splines in γ
    (:func:`~bayes_modirl.world.qgamma.gamma_qtables`, the tables the model uses) at the
    drawn γ. Ranked: the weights and the γ.
``sparse-laplace``, ``sparse-nuts``
    The sparse likelihood (``fit_sparse``, the decisions between samples summed out) by its
    Laplace approximation or by NUTS, on recordings at
    :attr:`CalibrationSettings.sparse_rate_hz` of walks simulated in the default world
    (each simulation its own layout): ``w ~ Dirichlet(alpha)``, ``eta ~ LogNormal(log 10,
    1.5)``, the walk's positions recorded exactly, every interval started at its sample
    with the spread :attr:`CalibrationSettings.sparse_sigma`, the step count and the
    lattice's offset given, no action bias. Ranked: the weights and η. Not in the default
    set (``--samplers all`` or by name): a fit costs seconds, not milliseconds.

Besides the uniformity tests, the report gives each parameter's coverage of its central
94 % interval (the share of ranks inside it).

Each fit runs one chain of ``n_kept * max_thin`` draws; the kept draws are spaced by the
chain's smallest bulk ESS over the ranked parameters (:func:`~bayes_modirl.inference.sbc.thin`).

Outputs in ``--out DIR``
------------------------
- ``<sampler>_ranks.csv``: one row per simulation (``simulation``, ``fit_seed``, ``stride``,
  ``ess_bulk_min``, ``divergences``, ``seconds``, ``rank_<parameter>``,
  ``truth_<parameter>``; a fit that raised instead has its ``error`` and no ranks, and is
  counted as ``n_failed`` in the report), rewritten atomically after every simulation, so an
  interrupted run loses at most the simulation in progress; running the same command again
  continues where it stopped, and gives the same ranks as an uninterrupted run (every
  simulation has its own seed);
- ``settings.json``: the settings the ranks belong to (a rerun with other settings into the
  same folder is refused);
- ``calibration.json``: per sampler and parameter the p-values of the three uniformity tests
  (chi-square on binned ranks, Kolmogorov--Smirnov on randomised PIT values, the ECDF test of
  Säilynoja et al. 2022), the Bonferroni-adjusted smallest p-value and the verdict at
  :attr:`CalibrationSettings.level`, counts of simulations with divergences or too few
  effective draws, times, the seed and the versions of the package and its libraries;
- ``<sampler>.png``: rank histograms with a pointwise band and ECDF-difference plots with a
  simultaneous band, both at probability :attr:`CalibrationSettings.band_prob`.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any, NamedTuple

import numpy as np
import pandas as pd
from matplotlib.figure import Figure

from bayes_modirl.errors import FitError, InputError
from bayes_modirl.provenance import package_versions
from bayes_modirl.workflow.files import atomic_write, write_json
from bayes_modirl.workflow.io import state_columns
from bayes_modirl.world.qtables import QTables, load_qtables

if TYPE_CHECKING:
    import xarray as xr

__all__ = [
    "DEFAULT_SAMPLERS",
    "FULL",
    "QUICK",
    "SAMPLERS",
    "CalibrationSettings",
    "calibrate",
    "format_report",
    "plot_ranks",
    "read_ranks",
]

SAMPLERS: dict[str, str] = {
    "nuts": "NUTS, eta fixed",
    "nuts-eta-free": "NUTS, eta free",
    "gridwalk": "Gridwalk, eta fixed",
    "hierarchical": "hierarchical NUTS (logistic-normal), eta fixed",
    "nuts-gamma-free": "NUTS, eta fixed, gamma free",
    "sparse-laplace": "sparse recordings (3.3 Hz): the Laplace approximation, eta free",
    "sparse-nuts": "sparse recordings (3.3 Hz): NUTS, eta free",
}
"""Samplers that :func:`calibrate` checks, with a description."""

DEFAULT_SAMPLERS: tuple[str, ...] = tuple(s for s in SAMPLERS if not s.startswith("sparse-"))
"""The samplers :func:`calibrate` checks by default (the sparse ones only when named)."""


@dataclass(frozen=True)
class CalibrationSettings:
    """Sizes and model settings of a calibration run.

    Attributes
    ----------
    simulations : int
        Simulations per single-subject sampler (``nuts``, ``nuts-eta-free``, ``gridwalk``,
        ``nuts-gamma-free``).
    hierarchical_simulations : int
        Simulations of the hierarchical sampler.
    sparse_simulations : int
        Simulations of each sparse sampler (``sparse-laplace``, ``sparse-nuts``).
    sparse_steps, sparse_rate_hz, sparse_sigma : int, float, float
        The sparse samplers' walks: model steps, the recording's rate (Hz) and the spread
        (m) of a recorded position about the walker's that the fit assumes.
    n_kept : int
        Posterior draws per rank, L (ranks lie in ``0..L``).
    bins : int
        Bins of the chi-square test and the histograms; divides ``n_kept + 1``.
    n_steps : int
        Steps of the single-subject data.
    n_subjects, subject_steps : int
        Cohort of the hierarchical model: subjects and steps per subject.
    warmup, max_thin : int
        NUTS warm-up and the largest thinning stride (a chain has ``n_kept * max_thin``
        draws), single-subject models.
    gridwalk_warmup, gridwalk_max_thin : int
        The same for Gridwalk, whose draws are cheap but strongly autocorrelated.
    hierarchical_warmup, hierarchical_max_thin : int
        The same for the hierarchical model.
    eta : float
        The fixed inverse temperature (the paper's 30).
    alpha : float
        Dirichlet concentration of the weights' prior.
    delta : float
        Gridwalk's grid step.
    target_accept, hierarchical_target_accept : float
        NUTS target acceptance (the package's defaults for the two models).
    level : float
        Level of the uniformity verdict (family-wise per sampler, Bonferroni).
    band_prob : float
        Probability of the plotted bands.
    """

    simulations: int = 4000
    hierarchical_simulations: int = 2000
    sparse_simulations: int = 200
    n_kept: int = 99
    bins: int = 20
    n_steps: int = 100
    n_subjects: int = 30
    subject_steps: int = 50
    sparse_steps: int = 300
    sparse_rate_hz: float = 3.3
    sparse_sigma: float = 0.01
    warmup: int = 300
    max_thin: int = 10
    gridwalk_warmup: int = 500
    gridwalk_max_thin: int = 200
    hierarchical_warmup: int = 300
    hierarchical_max_thin: int = 8
    eta: float = 30.0
    alpha: float = 1.0
    delta: float = 0.05
    target_accept: float = 0.8
    hierarchical_target_accept: float = 0.95
    level: float = 0.01
    band_prob: float = 0.99

    def __post_init__(self) -> None:
        positive = [f.name for f in dataclasses.fields(self) if f.type in ("int", int)]
        for name in positive:
            if getattr(self, name) < (0 if name.endswith("warmup") else 1):
                raise InputError(f"calibration setting {name} must be positive")
        if self.bins < 2 or (self.n_kept + 1) % self.bins:
            raise InputError(
                f"calibration bins ({self.bins}) must divide n_kept + 1 ({self.n_kept + 1})"
            )

    def simulations_of(self, sampler: str) -> int:
        """Number of simulations of ``sampler``."""
        if sampler.startswith("sparse-"):
            return self.sparse_simulations
        return self.hierarchical_simulations if sampler == "hierarchical" else self.simulations

    def model_settings(self) -> dict[str, Any]:
        """Everything that fixes the ranks of one simulation (the counts of simulations aside)."""
        out = dataclasses.asdict(self)
        counts = ("simulations", "hierarchical_simulations", "sparse_simulations")
        for key in (*counts, "level", "band_prob"):
            out.pop(key)
        return out


FULL = CalibrationSettings()
"""The default size: 4,000 simulations per single-subject sampler, 2,000 hierarchical, 200 per
sparse sampler, L = 99."""

QUICK = CalibrationSettings(
    simulations=100,
    hierarchical_simulations=60,
    sparse_simulations=40,
    n_kept=49,
    bins=10,
    n_steps=60,
    n_subjects=3,
    subject_steps=40,
    sparse_steps=150,
    warmup=200,
    max_thin=6,
    gridwalk_warmup=300,
    gridwalk_max_thin=200,
    hierarchical_warmup=200,
    hierarchical_max_thin=6,
)
"""A small run (minutes): 100 simulations per single-subject sampler, 60 hierarchical, 40 per
sparse sampler, L = 49."""


class Outcome(NamedTuple):
    """One simulation's truth and posterior draws, before thinning and ranking.

    Attributes
    ----------
    truth : numpy.ndarray, shape (P,)
        The parameters drawn from the prior.
    draws : numpy.ndarray, shape (C, D, P)
        Posterior draws of the same parameters.
    divergences : int or None
        NUTS divergent transitions (``None`` for Gridwalk).
    """

    truth: np.ndarray
    draws: np.ndarray
    divergences: int | None


class _Sampler(NamedTuple):
    """A sampler under calibration: its ranked parameters and one simulate-and-fit step.

    ``run(rng, fit_seed)`` draws from the prior (with ``rng``), simulates the data, fits with
    ``fit_seed`` and returns an :class:`Outcome`; ``atol`` is the tie tolerance of the ranks.
    """

    parameters: tuple[str, ...]
    run: Callable[[np.random.Generator, int], Outcome]
    max_thin: int
    atol: float = 0.0


# ----------------------------------------------------------------------------- the data


def _features(qtables: QTables, n_subjects: int, n_steps: int, seed: int) -> np.ndarray:
    """Feature tensors of simulated walks, shape (n_subjects, n_steps, N, A)."""
    states = _states(qtables, n_subjects, n_steps, seed).reshape(n_subjects * n_steps, -1)
    n, _, a = qtables.shape
    return qtables.features(states).reshape(n_subjects, n_steps, n, a)


def _states(qtables: QTables, n_subjects: int, n_steps: int, seed: int) -> np.ndarray:
    """Module states of simulated walks, shape (n_subjects, n_steps, N) int."""
    from bayes_modirl.workflow.simulate import simulate_study

    study = simulate_study(
        [0.5, 0.3, 0.2],
        30.0,
        n_subjects=n_subjects,
        n_trials=1,
        n_steps=n_steps,
        seed=seed,
        qtables=qtables,
    )
    states = study.steps[state_columns(qtables.modules)].to_numpy()
    return states.reshape(n_subjects, n_steps, len(qtables.modules))


def _softmax_actions(
    rng: np.random.Generator, F: np.ndarray, w: np.ndarray, eta: float
) -> np.ndarray:
    """One action per step from the joint softmax of ``eta * sum_n w_n F[t, n, :]``.

    NumPy only (independent of the package's JAX likelihood). ``F`` has shape (T, N, A) and
    ``w`` shape (N,); returns int32 actions of shape (T,).
    """
    logits = eta * np.einsum("tna,n->ta", F, w)
    p = np.exp(logits - logits.max(axis=1, keepdims=True))
    cdf = np.cumsum(p / p.sum(axis=1, keepdims=True), axis=1)
    u = rng.random(len(F))
    return np.minimum((u[:, None] > cdf).sum(axis=1), F.shape[2] - 1).astype(np.int32)


# ----------------------------------------------------------------------------- samplers


def _nuts_posterior(
    settings: CalibrationSettings,
    F: np.ndarray | None,
    actions: np.ndarray,
    fit_seed: int,
    modules: tuple[str, ...],
    **model: Any,
) -> tuple[xr.Dataset, int]:
    """One chain of NUTS, as the calibration runs it, on one simulated data set (no
    pointwise log-likelihood or posterior predictive).

    Parameters
    ----------
    settings
        The chain's length (``n_kept * max_thin`` draws after ``warmup``) and step-size
        target.
    F : numpy.ndarray, shape (T, N, A), or None
        Unit Q-values (``None`` for free γ: ``gamma_tables`` and ``states`` in ``model``).
    actions : numpy.ndarray of int, shape (T,)
        The simulated actions.
    fit_seed
        The fit's seed.
    modules
        Module names, in order.
    **model
        The model's options, as :func:`~bayes_modirl.inference.nuts.nuts_arguments` takes
        them (``eta``, ``alpha``, ``gamma_tables``, ``states``...).

    Returns
    -------
    posterior : xarray.Dataset
        The draws, each of shape (1, D, ...).
    divergences : int
        Divergent transitions in the chain.
    """
    from bayes_modirl.inference import run_nuts
    from bayes_modirl.inference.nuts import nuts_arguments

    dt = run_nuts(
        F,
        actions,
        **nuts_arguments(
            draws=settings.n_kept * settings.max_thin,
            warmup=settings.warmup,
            chains=1,
            seed=fit_seed,
            target_accept=settings.target_accept,
            pointwise=False,
            modules=modules,
            **model,
        ),
    )
    divergences = int(dt["sample_stats"].dataset["diverging"].values.sum())
    return dt["posterior"].dataset, divergences


def _single_subject(
    name: str, settings: CalibrationSettings, F: np.ndarray, modules: tuple[str, ...]
) -> _Sampler:
    """``nuts``, ``nuts-eta-free`` or ``gridwalk`` on features ``F`` of shape (T, N, A)."""
    from bayes_modirl.inference import ETA_PRIOR, run_gridwalk
    from bayes_modirl.inference.gridwalk import GridwalkSettings

    n_modules = F.shape[1]
    alpha = np.full(n_modules, settings.alpha)
    eta_free = name == "nuts-eta-free"
    parameters = _sampler_parameters(name, modules)

    if name == "gridwalk":
        units = round(1.0 / settings.delta)

        def run(rng: np.random.Generator, fit_seed: int) -> Outcome:
            w = rng.multinomial(units, rng.dirichlet(alpha)) / units
            actions = _softmax_actions(rng, F, w, settings.eta)
            dt = run_gridwalk(
                F,
                actions,
                eta=settings.eta,
                alpha=alpha,
                seed=fit_seed,
                modules=modules,
                pointwise=False,
                sampler=GridwalkSettings(
                    delta=settings.delta,
                    draws=settings.n_kept * settings.gridwalk_max_thin,
                    warmup=settings.gridwalk_warmup,
                    chains=1,
                ),
            )
            return Outcome(w, dt["posterior"].dataset["w"].values, None)

        return _Sampler(parameters, run, settings.gridwalk_max_thin, atol=1e-9)

    def run(rng: np.random.Generator, fit_seed: int) -> Outcome:
        w = rng.dirichlet(alpha)
        eta = float(rng.lognormal(*ETA_PRIOR)) if eta_free else settings.eta
        actions = _softmax_actions(rng, F, w, eta)
        post, divergences = _nuts_posterior(
            settings, F, actions, fit_seed, modules, eta=None if eta_free else eta, alpha=alpha
        )
        draws = post["w"].values
        truth = w
        if eta_free:
            draws = np.concatenate([draws, post["eta"].values[..., None]], axis=-1)
            truth = np.append(w, eta)
        return Outcome(truth, draws, divergences)

    return _Sampler(parameters, run, settings.max_thin)


def _gamma_free(
    settings: CalibrationSettings, states: np.ndarray, modules: tuple[str, ...], world: Any
) -> _Sampler:
    """NUTS with free γ on the module states (T, N) of a walk in ``world``
    (:class:`~bayes_modirl.world.config.WorldConfig`)."""
    from bayes_modirl.world.qgamma import gamma_qtables

    tables = gamma_qtables(world)
    n_modules = states.shape[1]
    alpha = np.full(n_modules, settings.alpha)
    rows = np.arange(n_modules)[None, :]

    def run(rng: np.random.Generator, fit_seed: int) -> Outcome:
        w = rng.dirichlet(alpha)
        gamma = rng.uniform(tables.low, tables.high, n_modules)
        actions = _softmax_actions(rng, tables.interpolate(gamma)[rows, states], w, settings.eta)
        post, divergences = _nuts_posterior(
            settings,
            None,
            actions,
            fit_seed,
            modules,
            eta=settings.eta,
            alpha=alpha,
            gamma_tables=tables,
            states=states,
        )
        draws = np.concatenate([post["w"].values, post["gamma"].values], axis=-1)
        return Outcome(np.concatenate([w, gamma]), draws, divergences)

    return _Sampler(_sampler_parameters("nuts-gamma-free", modules), run, settings.max_thin)


def _hierarchical(
    settings: CalibrationSettings, F: np.ndarray, modules: tuple[str, ...]
) -> _Sampler:
    """The logistic-normal hierarchical model on a cohort's features ``F`` (S, T, N, A).

    Each simulation draws the population and the subjects from the model's own prior
    (``numpyro.infer.Predictive``, the model's generative form), then fits them as
    :func:`~bayes_modirl.inference.hierarchical.run_hierarchical` does: Laplace whitening
    of every subject, centred or non-centred by the data
    (:func:`~bayes_modirl.inference.cohort.choose_centring`). One compiled sampler serves
    each choice.
    """
    import jax
    import jax.numpy as jnp
    from numpyro.infer import Predictive

    from bayes_modirl.inference.cohort import (
        Whitening,
        choose_centring,
        chosen_features,
        cohort_arrays,
        conditional_whitening,
        split_coordinates,
        subject_blocks,
        subject_laplace,
    )
    from bayes_modirl.inference.hierarchical import hierarchical_model
    from bayes_modirl.inference.nuts_core import NutsSettings, compile_nuts

    S, T, N, A = F.shape
    population = "logistic-normal"
    rows = cohort_arrays(F, np.zeros((S, T), int), np.ones((S, T), bool), collapse_rows=False)
    F_rows = jnp.asarray(rows.F)
    group = np.zeros(S, np.int32)
    eta = jnp.asarray(settings.eta, dtype=jnp.float32)
    sites = ("pop_w", "sigma", "w")
    model = partial(hierarchical_model, n_groups=1, population=population)
    prior = jax.jit(
        lambda key, F, group, eta: Predictive(
            model, num_samples=1, return_sites=[*sites, "action"]
        )(key, F, None, group, eta)
    )
    blocks = subject_blocks(N, A, eta_free=False, action_bias=False)
    samplers: dict[tuple[str, ...], Any] = {}
    parameters = _sampler_parameters("hierarchical", modules)

    def run(rng: np.random.Generator, fit_seed: int) -> Outcome:
        key_prior, key_fit = jax.random.split(jax.random.key(fit_seed))
        draw = prior(key_prior, F_rows, group, eta)
        truth = np.concatenate(
            [
                np.asarray(draw["pop_w"])[0, 0],
                np.asarray(draw["sigma"])[0, 0],
                np.asarray(draw["w"])[0, 0],
            ]
        )
        actions = np.asarray(draw["action"])[0]  # (S, T)
        counts = np.zeros((A, S, T), np.float32)
        counts[actions, np.arange(S)[:, None], np.arange(T)[None, :]] = 1.0
        laplace = subject_laplace(rows.F, counts, eta=settings.eta, action_bias=False)
        noncentred, cen, nonc = split_coordinates(
            blocks, choose_centring(laplace, group, blocks), population
        )
        whitening = conditional_whitening(laplace, np.asarray(cen), np.asarray(nonc))
        if noncentred not in samplers:
            nuts = NutsSettings(
                warmup=settings.hierarchical_warmup,
                draws=settings.n_kept * settings.hierarchical_max_thin,
                chains=1,
                target_accept=settings.hierarchical_target_accept,
            )
            samplers[noncentred] = compile_nuts(
                partial(model, noncentred=noncentred), nuts, sites=sites
            )
        values, stats = samplers[noncentred](
            key_fit,
            F_rows,
            jnp.asarray(counts),
            group,
            eta,
            Whitening(*(jnp.asarray(x, jnp.float32) for x in whitening)),
            jnp.asarray(chosen_features(rows.F, counts)),
        )
        draws = np.concatenate(
            [
                np.asarray(values["pop_w"])[:, :, 0],
                np.asarray(values["sigma"])[:, :, 0],
                np.asarray(values["w"])[:, :, 0],
            ],
            axis=-1,
        )
        return Outcome(truth, draws, int(np.asarray(stats["diverging"]).sum()))

    return _Sampler(parameters, run, settings.hierarchical_max_thin)


def _sparse(
    name: str, settings: CalibrationSettings, modules: tuple[str, ...], world: Any
) -> _Sampler:
    """``sparse-laplace`` or ``sparse-nuts``: a walk simulated in ``world`` (a
    :class:`~bayes_modirl.world.config.WorldConfig`) at weights and η from the prior,
    recorded at the settings' rate, fitted by ``fit_sparse`` (module docstring)."""
    import warnings

    from bayes_modirl.inference import ETA_PRIOR
    from bayes_modirl.workflow.simulate import simulate_study, tracker_recording
    from bayes_modirl.workflow.sparse import fit_sparse
    from bayes_modirl.world.tracker import Tracker

    qtables = load_qtables(world)
    alpha = np.full(len(modules), settings.alpha)
    method = name.removeprefix("sparse-")
    max_thin = _max_thin(name, settings)
    tracker = Tracker(rate_hz=settings.sparse_rate_hz, sway_m=0.0, noise_m=0.0)
    n = settings.sparse_steps

    def run(rng: np.random.Generator, fit_seed: int) -> Outcome:
        w = rng.dirichlet(alpha)
        eta = float(rng.lognormal(*ETA_PRIOR))
        walk_seed = int(rng.integers(2**31 - 1))
        study = simulate_study(w, eta, n_trials=1, n_steps=n, seed=walk_seed, qtables=qtables)
        recording = tracker_recording(study, tracker, seed=walk_seed)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # a short walk's held-out and sampler notes
            result = fit_sparse(
                recording, study.layout, method=method, position="sample", qtables=qtables,
                action_bias=False, seed=fit_seed, sigma=settings.sparse_sigma,
                alpha=settings.alpha, offsets=list(study.episodes.heading[:, 0]), n_steps=[n],
                draws=settings.n_kept * max_thin, warmup=settings.warmup, chains=1,
            )  # fmt: skip
        tree = result.fits[0].datatree
        post = tree["posterior"].dataset
        draws = np.concatenate([post["w"].values, post["eta"].values[..., None]], axis=-1)
        divergences = None
        if method == "nuts":
            divergences = int(tree["sample_stats"].dataset["diverging"].values.sum())
        return Outcome(np.append(w, eta), draws, divergences)

    return _Sampler(_sampler_parameters(name, modules), run, max_thin)


# ----------------------------------------------------------------------------- storage


def _ranks_path(out: Path, sampler: str) -> Path:
    return out / f"{sampler}_ranks.csv"


def read_ranks(out: Path | str, sampler: str) -> pd.DataFrame:
    """The ranks recorded so far for ``sampler`` in ``out`` (an empty table if none).

    Returns
    -------
    pandas.DataFrame
        One row per completed simulation, in simulation order.
    """
    path = _ranks_path(Path(out), sampler)
    if not path.exists():
        return pd.DataFrame()
    try:
        table = pd.read_csv(path)
    except (OSError, pd.errors.ParserError, pd.errors.EmptyDataError) as e:
        raise InputError(f"{path}: cannot read the recorded ranks ({e})") from None
    if "simulation" not in table.columns:
        raise InputError(f"{path}: not a table of calibration ranks (no 'simulation' column)")
    return table.sort_values("simulation", ignore_index=True)


def _write_ranks(out: Path, sampler: str, rows: list[dict[str, Any]]) -> None:
    table = pd.DataFrame(rows)
    atomic_write(_ranks_path(out, sampler), lambda p: table.to_csv(p, index=False))


def _check_settings(out: Path, settings: CalibrationSettings, seed: int, key: str) -> None:
    """Record the settings in ``out/settings.json``; refuse a folder made with other ones."""
    wanted = {"seed": seed, "qtables_key": key, **settings.model_settings()}
    path = out / "settings.json"
    if path.exists():
        try:
            found = json.loads(path.read_text())
        except (OSError, json.JSONDecodeError) as e:
            raise InputError(f"{path}: cannot read ({e})") from None
        differ = sorted(k for k in set(found) | set(wanted) if found.get(k) != wanted.get(k))
        if differ:
            raise InputError(
                f"{out}: holds a calibration made with other settings ({', '.join(differ)}); "
                f"use another --out folder, or delete this one to start again"
            )
        return
    write_json(path, wanted)


# ----------------------------------------------------------------------------- results


def _sampler_results(
    table: pd.DataFrame,
    parameters: Sequence[str],
    settings: CalibrationSettings,
    max_thin: int,
    rng: np.random.Generator,
) -> dict[str, Any]:
    from bayes_modirl.inference.sbc import uniformity_tests

    everything = table
    table = _ranked(table)
    tests = {
        p: uniformity_tests(table[f"rank_{p}"].to_numpy(), settings.n_kept, settings.bins, rng)
        for p in parameters
    }
    p_values = [v for t in tests.values() for v in t.values()]
    adjusted = min(1.0, len(p_values) * min(p_values))
    pit = {p: (table[f"rank_{p}"].to_numpy() + 0.5) / (settings.n_kept + 1) for p in parameters}
    coverage = {p: float(np.mean((u > 0.03) & (u < 0.97))) for p, u in pit.items()}
    divergent = None
    if table["divergences"].notna().any():
        divergent = int((table["divergences"].fillna(0) > 0).sum())
    return {
        "n_simulations": len(everything),
        "n_failed": len(everything) - len(table),
        "n_kept": settings.n_kept,
        "bins": settings.bins,
        "parameters": tests,
        "coverage_94": coverage,
        "min_p": min(p_values),
        "adjusted_p": adjusted,
        "level": settings.level,
        "uniform": bool(adjusted >= settings.level),
        "simulations_with_divergences": divergent,
        "simulations_with_ess_below_n_kept": int((table["ess_bulk_min"] < settings.n_kept).sum()),
        "median_stride": float(table["stride"].median()),
        "max_stride": max_thin,
        "fit_seconds_total": round(float(table["seconds"].sum()), 2),
    }


def _ranked(table: pd.DataFrame) -> pd.DataFrame:
    """The simulations of ``table`` whose fit ran (a failed fit is a row with its
    ``error`` and no ranks)."""
    if "error" not in table.columns:
        return table
    ran = table[table["error"].isna()]
    ranks = [c for c in ran.columns if c.startswith("rank_")]
    return ran.astype(dict.fromkeys(ranks, int))


def plot_ranks(
    ranks: dict[str, np.ndarray],
    n_kept: int,
    bins: int,
    *,
    title: str = "",
    p_values: dict[str, dict[str, float]] | None = None,
    band_prob: float = 0.99,
    seed: int = 0,
) -> Figure:
    """Rank histograms (top) and ECDF-difference plots (bottom), one column per parameter.

    Parameters
    ----------
    ranks : dict of str to numpy.ndarray
        Parameter name to its ranks, shape (M,), in ``0..n_kept``.
    n_kept : int
        L.
    bins : int
        Histogram bins (dividing ``n_kept + 1``).
    title : str
        Figure title.
    p_values : dict, optional
        Per parameter, the p-values of :func:`~bayes_modirl.inference.sbc.uniformity_tests`,
        printed in the column titles.
    band_prob : float, default 0.99
        Probability of the histogram's pointwise band and the ECDF's simultaneous band.
    seed : int
        Seed of the band's simulation.

    Returns
    -------
    matplotlib.figure.Figure
    """
    from bayes_modirl.inference.sbc import ecdf_band, histogram_band

    names = list(ranks)
    n_ranks = len(next(iter(ranks.values())))
    fig = Figure(figsize=(2.6 * len(names), 5.0), layout="constrained")
    axes = fig.subplots(2, len(names), squeeze=False, sharey="row")
    low, high = histogram_band(n_ranks, bins, band_prob)
    band = ecdf_band(n_ranks, n_kept, band_prob, np.random.default_rng(seed))
    for j, name in enumerate(names):
        r = np.asarray(ranks[name])
        counts = np.bincount(r * bins // (n_kept + 1), minlength=bins)
        top, bottom = axes[0, j], axes[1, j]
        top.bar(np.arange(bins), counts, width=1.0, color="C0", alpha=0.6)
        top.axhspan(low, high, color="0.4", alpha=0.2, lw=0, zorder=3)
        top.axhline(n_ranks / bins, color="0.3", lw=0.8, ls="--", zorder=4)
        top.set_xticks([])
        heading = name
        if p_values is not None:
            p = p_values[name]
            heading += f"\nχ² {p['chi_square']:.2f}  KS {p['ks']:.2f}  ECDF {p['ecdf']:.2f}"
        top.set_title(heading, fontsize=8)
        below = np.cumsum(np.bincount(r, minlength=n_kept + 1))[:-1] / n_ranks
        z = np.concatenate([[0.0], band.z, [1.0]])
        lower = np.concatenate([[0.0], band.lower - band.z, [0.0]])
        upper = np.concatenate([[0.0], band.upper - band.z, [0.0]])
        bottom.fill_between(z, lower, upper, color="0.85", lw=0)
        bottom.axhline(0, color="0.5", lw=0.8, ls="--")
        bottom.plot(z, np.concatenate([[0.0], below - band.z, [0.0]]), color="C0", lw=1.2)
        bottom.set_xlabel("fractional rank", fontsize=8)
        bottom.tick_params(labelsize=7)
        top.tick_params(labelsize=7)
    axes[0, 0].set_ylabel("simulations per bin", fontsize=8)
    axes[1, 0].set_ylabel("ECDF − uniform", fontsize=8)
    fig.suptitle(
        f"{title}  (M = {n_ranks}, L = {n_kept}; bands {band_prob:.0%})".strip(), fontsize=9
    )
    return fig


# ----------------------------------------------------------------------------- the run


def calibrate(
    out: Path | str,
    *,
    settings: CalibrationSettings = FULL,
    samplers: Sequence[str] = DEFAULT_SAMPLERS,
    seed: int = 0,
    qtables: QTables | None = None,
    progress: bool = True,
    command: str | None = None,
    client: Any = None,
) -> dict[str, Any]:
    """Run (or continue) simulation-based calibration and write its results to ``out``.

    Parameters
    ----------
    out : path
        Output folder (see the module docstring). Simulations already recorded there with
        the same settings are kept; only the missing ones run.
    settings : CalibrationSettings, default FULL
        Sizes and model settings (:data:`QUICK` for a small run).
    samplers : sequence of str
        Which of :data:`SAMPLERS` to check (default: :data:`DEFAULT_SAMPLERS`).
    seed : int, default 0
        Seed of the walks behind ``F`` and of every simulation.
    qtables : QTables, optional
        Unit Q-tables (default: the default world's).
    progress : bool, default True
        Progress bars on stderr.
    command : str, optional
        The command line, recorded in ``calibration.json``.
    client : distributed.Client, optional
        Run the simulations on the workers of this Dask client
        (:mod:`bayes_modirl.workflow.cluster`), each worker compiling each sampler once;
        the ranks are those of a run in this process (every simulation has its own seed),
        written as the simulations finish. Default: in this process.

    Returns
    -------
    dict
        The contents of ``calibration.json``.
    """
    from bayes_modirl.workflow.cluster import map_units

    samplers = list(dict.fromkeys(samplers))
    unknown = [s for s in samplers if s not in SAMPLERS]
    if unknown or not samplers:
        raise InputError(
            f"unknown sampler {unknown[0] if unknown else ''!r}; choose from {', '.join(SAMPLERS)}"
        )
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(f"--out {out}: is a file; expected a folder")
    qtables = qtables or load_qtables()
    out.mkdir(parents=True, exist_ok=True)
    _check_settings(out, settings, seed, qtables.config.key())
    start = time.perf_counter()
    modules = qtables.modules
    results: dict[str, Any] = {}
    F_single = F_cohort = states_single = None

    for index, name in enumerate(SAMPLERS):
        if name not in samplers:
            continue
        wall = time.perf_counter()
        if name == "hierarchical":
            if F_cohort is None:
                F_cohort = _features(qtables, settings.n_subjects, settings.subject_steps, seed + 1)
            F = F_cohort
        elif name.startswith("sparse-"):  # walks of their own, one per simulation
            F = np.zeros(0)
        elif name == "nuts-gamma-free":  # the same walk as the other samplers', as states
            if states_single is None:
                states_single = _states(qtables, 1, settings.n_steps, seed)[0]
            F = states_single
        else:
            if F_single is None:
                F_single = _features(qtables, 1, settings.n_steps, seed)[0]
            F = F_single
        parameters = _sampler_parameters(name, modules)

        total = settings.simulations_of(name)
        table = read_ranks(out, name)
        recorded = table[table["simulation"] < total].to_dict("records") if len(table) else []
        rows = {int(r["simulation"]): r for r in recorded}

        def record(i: int, row: dict[str, Any], name: str = name, rows: dict = rows) -> None:
            rows[i] = row
            _write_ranks(out, name, [rows[k] for k in sorted(rows)])

        map_units(
            _simulation,
            {i: (seed, index, i) for i in range(total) if i not in rows},
            shared=(name, settings, F, modules, qtables.config),
            client=client,
            on_result=record,
            desc=f"calibrating {name}",
            unit="sim",
            progress=progress,
            initial=len(rows),
            total=total,
        )
        rows = [rows[k] for k in sorted(rows)]

        table = pd.DataFrame(rows).sort_values("simulation", ignore_index=True)
        results[name] = _sampler_report(out, name, table, parameters, settings, seed, index)
        results[name]["wall_seconds_this_run"] = round(time.perf_counter() - wall, 2)

    report = {
        "command": command,
        "seed": seed,
        "settings": dataclasses.asdict(settings),
        "qtables_key": qtables.config.key(),
        "versions": package_versions(),
        "wall_seconds_this_run": round(time.perf_counter() - start, 2),
        "samplers": results,
    }
    write_json(out / "calibration.json", report)
    return report


def _sampler_report(
    out: Path,
    name: str,
    table: pd.DataFrame,
    parameters: tuple[str, ...],
    settings: CalibrationSettings,
    seed: int,
    index: int,
) -> dict[str, Any]:
    """One sampler's uniformity tests and coverage from its ranks, and its rank plot
    (``<name>.png`` in ``out``)."""
    rng = np.random.default_rng(np.random.SeedSequence([seed, index, 2**31]))
    max_thin = _max_thin(name, settings)
    res = _sampler_results(table, parameters, settings, max_thin, rng)
    res["description"] = SAMPLERS[name]
    fig = plot_ranks(
        {p: _ranked(table)[f"rank_{p}"].to_numpy() for p in parameters},
        settings.n_kept,
        settings.bins,
        title=f"{name}: {SAMPLERS[name]}",
        p_values=res["parameters"],
        band_prob=settings.band_prob,
        seed=seed,
    )
    atomic_write(out / f"{name}.png", lambda p: fig.savefig(p, format="png", dpi=90))
    return res


def _sampler_parameters(name: str, modules: tuple[str, ...]) -> tuple[str, ...]:
    """The ranked parameters of sampler ``name``."""
    if name == "hierarchical":
        return tuple(f"{kind}_{m}" for kind in ("pop_w", "sigma", "subject_w") for m in modules)
    if name == "nuts-gamma-free":
        return tuple(f"{kind}_{m}" for kind in ("w", "gamma") for m in modules)
    eta_free = name == "nuts-eta-free" or name.startswith("sparse-")
    return tuple(f"w_{m}" for m in modules) + (("eta",) if eta_free else ())


def _max_thin(name: str, settings: CalibrationSettings) -> int:
    """The largest thinning stride of sampler ``name``."""
    if name == "hierarchical":
        return settings.hierarchical_max_thin
    if name == "sparse-laplace":  # independent draws
        return 1
    return settings.gridwalk_max_thin if name == "gridwalk" else settings.max_thin


def _make_sampler(
    name: str,
    settings: CalibrationSettings,
    F: np.ndarray,
    modules: tuple[str, ...],
    world: Any = None,
) -> _Sampler:
    """Sampler ``name`` on features ``F``: (T, N, A), (S, T, N, A) for ``hierarchical``, or
    module states (T, N) for ``nuts-gamma-free`` (whose splines in γ are ``world``'s)."""
    if name == "hierarchical":
        return _hierarchical(settings, F, modules)
    if name == "nuts-gamma-free":
        return _gamma_free(settings, F, modules, world)
    if name.startswith("sparse-"):
        return _sparse(name, settings, modules, world)
    return _single_subject(name, settings, F, modules)


def _simulation(
    name: str,
    settings: CalibrationSettings,
    F: np.ndarray,
    modules: tuple[str, ...],
    world: Any,
    seed: int,
    index: int,
    i: int,
) -> dict[str, Any]:
    """Simulation ``i`` of sampler ``name`` (``index`` in :data:`SAMPLERS`): its ranks row.

    ``F`` and ``world`` are the data and the world of :func:`_make_sampler`.

    The simulation's random numbers come from ``SeedSequence([seed, index, i])`` alone, so
    its row is the same wherever and in whatever order it runs. The sampler is made (and
    compiled) once per process and reused (:func:`~bayes_modirl.workflow.cluster.worker_cached`).
    """
    from bayes_modirl.inference.sbc import rank_statistic, thin
    from bayes_modirl.workflow.cluster import worker_cached

    F = np.asarray(F)
    digest = hashlib.sha1(F.tobytes()).hexdigest()
    world_key = None if world is None else world.key()
    key = ("calibration", name, settings, modules, F.shape, digest, world_key)
    sampler = worker_cached(key, lambda: _make_sampler(name, settings, F, modules, world))
    rng = np.random.default_rng(np.random.SeedSequence([seed, index, i]))
    fit_seed = int(rng.integers(2**31 - 1))
    tick = time.perf_counter()
    try:
        outcome = sampler.run(rng, fit_seed)
    except FitError as e:  # recorded, counted in the report, left out of the ranks
        row = {"simulation": i, "fit_seed": fit_seed, "stride": None, "ess_bulk_min": None}
        row.update(divergences=None, seconds=round(time.perf_counter() - tick, 4))
        return {**row, "error": str(e)}
    ess = _ess_bulk_min(outcome.draws)
    kept, stride = thin(outcome.draws, settings.n_kept, ess)
    ranks = rank_statistic(kept, outcome.truth, rng, atol=sampler.atol)
    row = {
        "simulation": i,
        "fit_seed": fit_seed,
        "stride": stride,
        "ess_bulk_min": round(ess, 2) if math.isfinite(ess) else None,
        "divergences": outcome.divergences,
        "seconds": round(time.perf_counter() - tick, 4),
    }
    row.update({f"rank_{p}": int(r) for p, r in zip(sampler.parameters, ranks, strict=True)})
    row.update(
        {f"truth_{p}": float(v) for p, v in zip(sampler.parameters, outcome.truth, strict=True)}
    )
    return row


def _ess_bulk_min(draws: np.ndarray) -> float:
    """Smallest bulk ESS over the parameters of draws (C, D, P); NaN if undefined."""
    from arviz_stats.base import array_stats

    ess = np.asarray(array_stats.ess(np.asarray(draws, float), chain_axis=0, draw_axis=1))
    return float(np.nanmin(ess)) if np.any(np.isfinite(ess)) else math.nan


def format_report(report: dict[str, Any]) -> str:
    """A plain-text table of a :func:`calibrate` report: p-values and the verdicts."""
    lines = [f"{'sampler':<15} {'parameter':<22} {'chi2 p':>8} {'KS p':>8} {'ECDF p':>8}"]
    for name, res in report["samplers"].items():
        for p, tests in res["parameters"].items():
            lines.append(
                f"{name:<15} {p:<22} {tests['chi_square']:>8.3f} {tests['ks']:>8.3f} "
                f"{tests['ecdf']:>8.3f}"
            )
    lines.append("")
    for name, res in report["samplers"].items():
        verdict = "uniform" if res["uniform"] else "NOT uniform"
        lines.append(
            f"{name}: {res['n_simulations']} simulations, adjusted p = {res['adjusted_p']:.3f} "
            f"-> {verdict} at the {res['level']:.0%} level"
        )
    return "\n".join(lines)
