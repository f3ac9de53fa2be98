"""Fitting encoded steps: one pooled fit or one fit per subject, summaries, saved results.

:func:`fit` is the package's main entry point in Python; ``bayes-modirl fit`` calls it.
Subjects fitted separately are padded to a common number of steps and masked, so a sampler
is compiled once and reused for every subject.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from bayes_modirl.errors import InputError
from bayes_modirl.provenance import package_versions
from bayes_modirl.workflow.files import staged_folder
from bayes_modirl.workflow.io import (
    read_qtables_csv,
    read_steps,
    state_columns,
    steps_world,
    validate_steps,
    world_sidecar,
)
from bayes_modirl.world.config import WorldConfig
from bayes_modirl.world.qtables import QTables, load_qtables
from bayes_modirl.world.worldfile import read_world

#: The ``subject`` of a fit that pools all rows.
POOLED = None


@dataclass(frozen=True)
class SubjectFit:
    """One entry of a study fit.

    Attributes
    ----------
    subject
        Subject label; ``None`` for a pooled fit; ``"population"`` (or
        ``"population:<group>"``) for a hierarchical model's population.
    summary
        The per-fit numbers of the ``--json`` schema (``n_steps``, ``weights``, ``eta``,
        ``beta``, ``action_bias``, ``fit_quality``, ``diagnostics``).
    seconds
        Wall time of the fit (for a hierarchical fit, of the whole model).
    datatree
        This fit's posterior or point estimate (``None`` inside a hierarchical fit, whose
        one DataTree is :attr:`StudyFit.datatree`).
    """

    subject: str | None
    summary: dict[str, Any]
    seconds: float
    datatree: Any = None

    def to_json(self) -> dict[str, Any]:
        """The per-fit object of the ``--json`` schema."""
        return {"subject": self.subject, **self.summary, "seconds": round(self.seconds, 4)}


@dataclass(frozen=True)
class StudyFit:
    """All fits of one call to :func:`fit`.

    Attributes
    ----------
    method
        The estimator.
    modules
        Module names, in order.
    fits
        One :class:`SubjectFit` per subject, or a single pooled one.
    datatree
        The one DataTree of a hierarchical fit (``None`` otherwise).
    seed
        The seed the fit was made with.
    versions
        Versions of Python, the package and its libraries when the fit was made
        (:func:`~bayes_modirl.provenance.package_versions`).
    world
        The world configuration whose Q-tables were used (``None`` for Q-tables from a file).
    qtables_source
        Where the Q-tables came from (their solver, or the file).
    contrasts
        The group contrasts of a hierarchical fit with several groups
        (:func:`~bayes_modirl.inference.summary.summarize_contrasts`: each group's
        population weights minus the first group's, per module); empty otherwise.
    not_fitted
        The subjects of a sparse fit that could not be fitted
        (:func:`~bayes_modirl.workflow.sparse.fit_sparse`): ``{"subject", "error",
        "seconds"}`` each, the error saying why and what would help; empty otherwise.
    """

    method: str
    modules: tuple[str, ...]
    fits: list[SubjectFit]
    datatree: Any = None
    seed: int | None = None
    versions: dict[str, str] = field(default_factory=package_versions)
    world: dict[str, Any] | None = None
    qtables_source: str | None = None
    contrasts: list[dict[str, Any]] = field(default_factory=list)
    not_fitted: list[dict[str, Any]] = field(default_factory=list)

    def to_json(self) -> dict[str, Any]:
        """The ``--json`` object.

        ``{"method", "modules", "seed", "versions", "world", "qtables", "fits": [...],
        "contrasts": [...]}``: ``world`` is the world configuration whose Q-tables were
        used (``None`` for Q-tables from a file), ``qtables`` where they came from (their
        solver, or the file). ``contrasts`` lists the group differences of a hierarchical
        fit, ``{"contrast": "B - A", "module", "mean", "sd", "hdi_low", "hdi_high",
        "p_greater_than_zero"}`` per later group and module (each group against the first,
        with the weights' interval probability); it is ``[]`` for a fit with one group and
        for fits that are not hierarchical. A sparse fit (``method`` ``"sparse-laplace"``,
        ``"sparse-nuts"`` or ``"sparse-mle"``) adds ``not_fitted``, the subjects it could not
        fit (its ``not_fitted``).
        """
        out = {
            "method": self.method,
            "modules": list(self.modules),
            "seed": self.seed,
            "versions": dict(self.versions),
            "world": self.world,
            "qtables": self.qtables_source,
            "fits": [f.to_json() for f in self.fits],
            "contrasts": [dict(c) for c in self.contrasts],
        }
        if self.method.startswith("sparse-"):
            out["not_fitted"] = [dict(f) for f in self.not_fitted]
        return out

    def summary(self, *, contrasts: bool = False) -> pd.DataFrame:
        """One row per fit and module: mean, sd, interval of the weights; η; diagnostics.

        The fit's ``fit_quality`` numbers (``log_score_per_step``, ``uniform_log_score``,
        ``marginal_log_score``, ``pseudo_r2``, ``accuracy``, ``baseline_accuracy``; empty
        for a population) repeat on each of its rows, and so, when any fit has intrinsic
        action preferences, do their posterior means (or estimates), one column
        ``action_bias_<a>`` per action ``a``. ``warnings`` holds the fit's diagnostic
        warnings joined by ``" | "`` (empty when there are none).

        With ``contrasts`` (as in ``summary.csv``), a hierarchical fit's group contrasts
        follow as rows of their own: ``subject`` ``"contrast:B - A"``, ``module``, and
        ``mean``, ``sd``, ``hdi_low``, ``hdi_high`` of the difference of the population
        weights, with a column ``p_greater_than_zero`` (empty on the other rows); their
        other columns are empty.

        A sparse fit's rows have, instead of the ``fit_quality`` and ``gamma`` columns, its
        walker's ``n_intervals``, ``sigma_mean`` (the tracker
        noise, m), ``gait_hz``, ``speed_m_s``, ``step_ratio``, its in-sample scores per
        sample interval (:data:`~bayes_modirl.inference.sparse_result.SPARSE_QUALITY_KEYS`)
        and its held-out ones, ``heldout_<key>`` for each of
        :data:`~bayes_modirl.inference.heldout.HELDOUT_KEYS` (empty for a walker
        of one trial).
        """
        from bayes_modirl.inference.fit_quality import QUALITY_KEYS

        n_actions = max((len(f.summary["action_bias"]["mean"]) for f in self._biased()), default=0)
        sparse = self.method.startswith("sparse-")
        rows = []
        for f in self.fits:
            s = f.summary
            quality = s.get("fit_quality") or {}
            bias = (s.get("action_bias") or {}).get("mean") or [None] * n_actions
            for n, m in enumerate(self.modules):
                rows.append(
                    {
                        "subject": "pooled" if f.subject is None else f.subject,
                        "module": m,
                        "mean": s["weights"]["mean"][n],
                        "sd": s["weights"]["sd"][n],
                        "hdi_low": s["weights"]["hdi_low"][n],
                        "hdi_high": s["weights"]["hdi_high"][n],
                        "beta": s["beta"][n] if s.get("beta") is not None else None,
                        "eta_mean": None if s["eta"] is None else s["eta"]["mean"],
                        "eta_sd": None if s["eta"] is None else s["eta"]["sd"],
                        "r_hat_max": s["diagnostics"]["r_hat_max"],
                        "ess_bulk_min": s["diagnostics"]["ess_bulk_min"],
                        "ess_tail_min": s["diagnostics"].get("ess_tail_min"),
                        "divergences": s["diagnostics"]["divergences"],
                        "n_steps": s["n_steps"],
                        **({} if sparse else {k: quality.get(k) for k in QUALITY_KEYS}),
                        **{f"action_bias_{a}": b for a, b in enumerate(bias)},
                        **({} if sparse else _gamma_columns(s.get("gamma"), n)),
                        **(_sparse_columns(s) if sparse else {}),
                        **_heldout_columns(quality),
                        "warnings": " | ".join(s["diagnostics"].get("warnings", [])),
                    }
                )
        table = pd.DataFrame(rows)
        if not (contrasts and self.contrasts):
            return table
        keys = ("mean", "sd", "hdi_low", "hdi_high", "p_greater_than_zero")
        extra = pd.DataFrame(
            [
                {"subject": f"contrast:{c['contrast']}", "module": c["module"]}
                | {k: c[k] for k in keys}
                for c in self.contrasts
            ]
        )
        table = table.assign(p_greater_than_zero=np.nan)
        return pd.concat([table, extra.reindex(columns=table.columns)], ignore_index=True)

    def explain(self, steps: pd.DataFrame | str | Path, **options: Any) -> pd.DataFrame:
        """What drove each decision of ``steps`` (the steps the fit was made from): every
        step's action probabilities, the modules' credits, the driver and the surprise
        (:func:`~bayes_modirl.workflow.explain.explain`; ``options``: ``qtables``,
        ``ci_prob``)."""
        from bayes_modirl.workflow.explain import explain

        return explain(self, steps, **options)

    def overview(self) -> pd.DataFrame:
        """The short table a fit displays as: per fit and module the weight's mean and
        interval, η, the log score per step (per sample interval for a sparse fit) and the
        number of warnings."""
        table = self.summary()
        score = next(
            (c for c in ("log_score_per_step", "log_score_per_interval") if c in table), None
        )
        keep = ["subject", "module", "mean", "hdi_low", "hdi_high", "eta_mean", score]
        out = table[[c for c in keep if c is not None]].copy()
        out["warnings"] = [len(w.split(" | ")) if w else 0 for w in table["warnings"]]
        return out.round(3)

    def _headline(self) -> str:
        n = len(self.fits)
        fits = "one pooled fit" if n == 1 and self.fits[0].subject is None else f"{n} fits"
        extra = f", {len(self.not_fitted)} not fitted" if self.not_fitted else ""
        return f"StudyFit: {self.method}, {fits}{extra}; modules {', '.join(self.modules)}"

    def __repr__(self) -> str:
        return self._headline() + "\n" + self.overview().to_string(index=False)

    def _repr_html_(self) -> str:
        import html

        return f"<p><b>{html.escape(self._headline())}</b></p>" + self.overview().to_html(
            index=False, na_rep=""
        )

    def _has_gamma(self) -> bool:
        """Whether any fit inferred the discount factors."""
        return any(f.summary.get("gamma") is not None for f in self.fits)

    def _biased(self) -> list[SubjectFit]:
        """The fits that have intrinsic action preferences."""
        return [f for f in self.fits if f.summary.get("action_bias") is not None]

    def save(self, out: Path | str) -> list[Path]:
        """Write the DataTree(s) as NetCDF and ``summary.csv`` (+ ``fit.json``) to ``out``.

        ``summary.csv`` is :meth:`summary` with the group contrasts (``contrasts=True``).

        Files: ``fit.nc`` for a pooled or hierarchical fit, ``fit_<subject>.nc`` per subject
        otherwise, and ``horizon.png`` (:func:`~bayes_modirl.workflow.report.plot_horizons`)
        for fits that inferred the discount factors. All are staged and moved into place only
        when complete.
        """
        out = Path(out)
        written = []
        trees = (
            {"fit.nc": self.datatree}
            if self.datatree is not None
            else {
                ("fit.nc" if f.subject is None else f"fit_{_safe(f.subject)}.nc"): f.datatree
                for f in self.fits
            }
        )
        with staged_folder(out) as stage:
            for name, tree in trees.items():
                tree.attrs["world"] = json.dumps(self.world, sort_keys=True)
                tree.attrs["qtables"] = str(self.qtables_source)
                tree.to_netcdf(stage / name, engine="h5netcdf")
                written.append(out / name)
            self.summary(contrasts=True).to_csv(stage / "summary.csv", index=False)
            if self._has_gamma() and self.datatree is None:
                from bayes_modirl.workflow.report import plot_horizons

                plot_horizons(
                    {"pooled" if f.subject is None else f.subject: f.datatree for f in self.fits},
                    stage / "horizon.png",
                )
                written.append(out / "horizon.png")
            (stage / "fit.json").write_text(json.dumps(self.to_json(), indent=2) + "\n")
        return [*written, out / "summary.csv", out / "fit.json"]


def _sparse_columns(s: Mapping[str, Any]) -> dict[str, Any]:
    """A sparse fit's own columns of :meth:`StudyFit.summary`."""
    from bayes_modirl.inference.sparse_result import SPARSE_QUALITY_KEYS

    quality = s.get("fit_quality") or {}
    sigma = (s.get("sigma") or {}).get("mean")
    return {
        "n_intervals": s.get("n_intervals"),
        "sigma_mean": sigma if np.ndim(sigma) == 0 else ",".join(f"{v:g}" for v in sigma),
        "gait_hz": s.get("gait_hz"),
        "speed_m_s": s.get("speed_m_s"),
        "step_ratio": s.get("step_ratio"),
        **{k: quality.get(k) for k in SPARSE_QUALITY_KEYS},
    }


def _heldout_columns(quality: Mapping[str, Any]) -> dict[str, Any]:
    """``heldout_<key>`` for each number of the fit's held-out quality (empty without)."""
    from bayes_modirl.inference.heldout import HELDOUT_KEYS

    held = quality.get("heldout") or {}
    return {f"heldout_{k}": held.get(k) for k in HELDOUT_KEYS}


def _gamma_columns(gamma: Mapping[str, Any] | None, n: int) -> dict[str, Any]:
    """``gamma_mean``, ``gamma_sd``, ``gamma_hdi_low``, ``gamma_hdi_high`` of module ``n``."""
    keys = ("mean", "sd", "hdi_low", "hdi_high")
    return {f"gamma_{k}": None if gamma is None else gamma[k][n] for k in keys}


def _entry(subject: str | None, res: Any) -> SubjectFit:
    return SubjectFit(subject, res.summary, res.seconds, res.datatree)


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in str(name))


def parse_eta(value: str | float | None) -> float | None:
    """``"free"`` / ``None`` → None (inferred); a positive number → fixed η."""
    if value is None or (isinstance(value, str) and value.strip().lower() == "free"):
        return None
    try:
        eta = float(value)
    except (TypeError, ValueError):
        raise InputError(f"eta must be a positive number or 'free', got {value!r}") from None
    if not (np.isfinite(eta) and eta > 0):
        raise InputError(f"eta must be a positive number or 'free', got {value!r}")
    return eta


def parse_gamma(
    value: str | float | Sequence[float] | Mapping[str, float] | None, modules: Sequence[str]
) -> str | tuple[float, ...] | None:
    """The discount factors of a fit: the world's, free, or fixed to given values.

    Parameters
    ----------
    value
        ``None`` (the world's γ); ``"free"`` (inferred); one number for all modules; one
        per module in order (a sequence, or text ``"0.9,0.8,0.95"``); or by name (a mapping,
        or text ``"walkway=0.8"``; modules not named keep the world's γ).
    modules
        Module names, in order.

    Returns
    -------
    None, "free", tuple of float or dict
        ``None``, ``"free"``, one value per module (N,), or ``{name: value}`` for some.

    Raises
    ------
    InputError
        For values outside [0, 1), unknown module names or a wrong count.
    """
    if value is None:
        return None
    if isinstance(value, str):
        text = value.strip().lower()
        if text == "free":
            return "free"
        parts = [p.strip() for p in value.split(",") if p.strip()]
        if parts and all("=" in p for p in parts):
            value = {k.strip(): v for k, v in (p.split("=", 1) for p in parts)}
        else:
            value = parts
    if isinstance(value, Mapping):
        unknown = [k for k in value if k not in modules]
        if unknown:
            raise InputError(f"--gamma names unknown module {unknown[0]!r} ({', '.join(modules)})")
        named = {k: _discount(v) for k, v in value.items()}
        return tuple(named.get(m) for m in modules)  # type: ignore[return-value]
    values = [value] if np.ndim(value) == 0 else list(value)  # type: ignore[arg-type]
    if len(values) == 1:
        values = values * len(modules)
    if len(values) != len(modules):
        raise InputError(
            f"--gamma needs 'free', one value, or one per module ({', '.join(modules)}); "
            f"got {len(values)}"
        )
    return tuple(_discount(v) for v in values)


def _discount(value: Any) -> float:
    try:
        g = float(value)
    except (TypeError, ValueError):
        raise InputError(f"a discount factor must be a number in [0, 1), got {value!r}") from None
    if not 0.0 <= g < 1.0:
        raise InputError(f"a discount factor must be a number in [0, 1), got {value!r}")
    return g


def with_gamma(
    qtables: QTables, gamma: str | tuple[float | None, ...] | None
) -> tuple[QTables, Any]:
    """The Q-tables of a fit with :func:`parse_gamma`'s γ, and the splines of a free γ.

    Returns
    -------
    qtables : QTables
        Those given (γ ``None`` or free: the world's γ) or those of the world with the
        fixed γ (modules given ``None`` keep the world's).
    gamma_tables : GammaQTables or None
        The splines in γ (:func:`~bayes_modirl.world.qgamma.gamma_qtables`) when free.
    """
    if gamma is None:
        return qtables, None
    if qtables.config is None:
        raise InputError(
            "--gamma needs the Q-tables of a world (value iteration at other discount factors); "
            "Q-tables read from a file have fixed discount factors"
        )
    if gamma == "free":
        from bayes_modirl.world.qgamma import gamma_qtables

        return qtables, gamma_qtables(qtables.config)
    return load_qtables(world_with_gamma(qtables.config, gamma)), None


def world_with_gamma(world: WorldConfig, gamma: tuple[float | None, ...]) -> WorldConfig:
    """The world with :func:`parse_gamma`'s fixed γ (N,); ``None`` keeps a module's own."""
    values = tuple(old if g is None else g for g, old in zip(gamma, world.gamma, strict=True))
    return world.with_gamma(values)


def subject_states(
    steps: pd.DataFrame, modules: Sequence[str], subjects: Sequence[str], pad_to: int | None = None
) -> np.ndarray:
    """Module state indices of several subjects, shape (S, T, N) int, zero-padded like
    :func:`subject_arrays` (the data of a free-γ fit)."""
    cols = state_columns(modules)
    groups = {s: g for s, g in steps.groupby("subject", sort=False)}
    T = pad_to or max(len(groups[s]) for s in subjects)
    out = np.zeros((len(subjects), T, len(cols)), np.int64)
    for i, s in enumerate(subjects):
        g = groups[s]
        out[i, : len(g)] = g[cols].to_numpy()
    return out


def trial_codes(steps: pd.DataFrame) -> np.ndarray:
    """A code per subject and trial for every step, shape (T,) int, in the table's order."""
    key = steps["subject"].astype(str) + "\x1f" + steps["trial"].astype(str)
    return pd.factorize(key)[0].astype(np.int64)


def subject_trials(
    steps: pd.DataFrame, subjects: Sequence[str], pad_to: int | None = None
) -> np.ndarray:
    """The trial of every step of several subjects, shape (S, T) int (a code per subject
    and trial; -1 on padding), laid out like :func:`subject_arrays`: the folds of the
    held-out fit quality."""
    codes = pd.Series(trial_codes(steps), index=steps.index)
    groups = {s: g for s, g in steps.groupby("subject", sort=False)}
    T = pad_to or max(len(groups[s]) for s in subjects)
    out = np.full((len(subjects), T), -1, np.int64)
    for i, s in enumerate(subjects):
        out[i, : len(groups[s])] = codes[groups[s].index].to_numpy()
    return out


def subject_arrays(
    steps: pd.DataFrame, qtables: QTables, subjects: Sequence[str], pad_to: int | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Padded feature tensors of several subjects.

    Returns
    -------
    F : numpy.ndarray
        Shape (S, T, N, A), zero-padded; T = ``pad_to`` or the longest subject.
    actions : numpy.ndarray
        Shape (S, T) int.
    mask : numpy.ndarray
        Shape (S, T) bool, False on padding.
    """
    cols = state_columns(qtables.modules)
    groups = {s: g for s, g in steps.groupby("subject", sort=False)}
    T = pad_to or max(len(groups[s]) for s in subjects)
    n, _, a = qtables.shape
    F = np.zeros((len(subjects), T, n, a))
    actions = np.zeros((len(subjects), T), np.int64)
    mask = np.zeros((len(subjects), T), bool)
    for i, s in enumerate(subjects):
        g = groups[s]
        k = len(g)
        F[i, :k] = qtables.features(g[cols].to_numpy())
        actions[i, :k] = g["action"].to_numpy()
        mask[i, :k] = True
    return F, actions, mask


def read_groups(groups: pd.DataFrame | Mapping[str, str] | str | Path) -> dict[str, str]:
    """Subject → group from a mapping, a table or a ``subjects.csv`` (``subject, group``)."""
    if isinstance(groups, Mapping):
        return {str(k): str(v) for k, v in groups.items()}
    from bayes_modirl.workflow.io import read_csv, require_columns, text_column

    where = "subjects"
    if isinstance(groups, str | Path):
        where = str(groups)
        groups = read_csv(groups, "subjects")
    require_columns(groups, where, ["subject", "group"])
    subj = text_column(groups, where, "subject")
    grp = text_column(groups, where, "group")
    return dict(zip(subj, grp, strict=True))


def fit_hierarchical(
    steps: pd.DataFrame,
    qtables: QTables,
    *,
    groups: Mapping[str, str] | None = None,
    eta: float | None = None,
    population: str = "logistic-normal",
    action_bias: bool = False,
    seed: int = 0,
    ci_prob: float | None = None,
    gamma_tables: Any = None,
    **options: Any,
) -> StudyFit:
    """Fit the hierarchical model to validated steps (see :func:`fit`); with
    ``gamma_tables`` (:class:`~bayes_modirl.world.qgamma.GammaQTables`) subject γ around a
    population γ per group."""
    from bayes_modirl.inference import DEFAULT_CI_PROB, summarize, summarize_contrasts
    from bayes_modirl.inference.diagnostics import warn_sampler_problems
    from bayes_modirl.inference.fit_quality import fit_quality_problems, warn_fit_quality
    from bayes_modirl.inference.hierarchical import (
        CohortDesign,
        CohortModel,
        cohort_arguments,
        cohort_views,
        run_hierarchical,
    )

    start = time.perf_counter()
    subjects = list(dict.fromkeys(steps["subject"]))
    if groups is None and "group" in steps.columns:
        groups = dict(zip(steps["subject"], steps["group"], strict=True))
    labels, group = group_codes(subjects, groups)
    F, actions, mask = subject_arrays(steps, qtables, subjects)
    gamma = None
    if gamma_tables is not None:
        states = subject_states(steps, qtables.modules, subjects, pad_to=mask.shape[1])
        gamma, F = (gamma_tables, states), None
    trial_labels = list(dict.fromkeys(steps["subject"] + ":" + steps["trial"]))
    trial = np.maximum(subject_trials(steps, subjects, pad_to=mask.shape[1]), 0)  # 0 on padding
    design = CohortDesign(
        group=group,
        trial=trial,
        subjects=subjects,
        groups=labels,
        trials=trial_labels,
        modules=qtables.modules,
    )
    model = CohortModel(
        eta=eta,
        population=population,
        action_bias=action_bias,
        noncentred=options.pop("noncentred", None),
    )
    dt = run_hierarchical(
        F, actions, mask, design=design, model=model, seed=seed, gamma=gamma,
        **cohort_arguments(options),
    )  # fmt: skip
    dt.attrs["heldout_by_subject"] = json.dumps(  # each subject's held-out quality
        _subjects_heldout(F, actions, mask, trial, subjects, eta, action_bias, gamma)
    )
    seconds = time.perf_counter() - start
    prob = ci_prob or DEFAULT_CI_PROB
    views = cohort_views(dt)
    fits = [
        SubjectFit(k, summarize(v, ci_prob=prob, warn=False), seconds) for k, v in views.items()
    ]
    method = str(dt.attrs["method"])
    if method == "vi-hierarchical":  # the draws are independent: PSIS k-hat is the check
        from bayes_modirl.inference.vi import vi_problems

        khat = float(dt.attrs["psis_khat"])
        problems = vi_problems({"khat": khat})
        for f in fits:
            f.summary["diagnostics"]["psis_khat"] = khat
            f.summary["diagnostics"]["warnings"] = [
                *problems,
                *f.summary["diagnostics"]["warnings"],
            ]
    # one warning for the whole fit: the views share the chains, so most problems (e.g.
    # divergences) would otherwise repeat once per subject; a poor fit is the subject's own
    where: dict[str, list[str]] = {}
    poor_fit = []
    for f in fits:
        own = fit_quality_problems(
            f.summary["fit_quality"], action_bias=f.summary.get("action_bias") is not None
        )
        poor_fit += [f"{f.subject}: {p}" for p in own]
        for problem in f.summary["diagnostics"]["warnings"]:
            if problem not in own:
                where.setdefault(problem, []).append(f.subject)
    warn_sampler_problems(
        [p if len(w) == len(fits) else f"{p} [{', '.join(w)}]" for p, w in where.items()],
        stacklevel=3,
    )
    warn_fit_quality(poor_fit, stacklevel=3)
    contrasts = summarize_contrasts(dt, ci_prob=prob)
    return StudyFit(method, qtables.modules, fits, dt, contrasts=contrasts)


def _subjects_heldout(
    F: np.ndarray,
    actions: np.ndarray,
    mask: np.ndarray,
    trial: np.ndarray,
    subjects: list[str],
    eta: float | None,
    action_bias: bool,
    gamma: tuple[Any, np.ndarray] | None = None,
) -> dict[str, Any]:
    """Each subject's held-out fit quality in a hierarchical fit: exact k-fold by trial
    (:func:`~bayes_modirl.inference.heldout.heldout_by_trial`) of the subject's own model,
    refitted by maximum likelihood on its other trials (with free γ, every module's γ
    too, on the splines' range); ``None`` for a subject of one trial. Arrays of shapes
    (S, T, N, A) (``None`` with ``gamma``: the splines and the module states (S, T, N)),
    (S, T), (S, T), (S, T) as the cohort's."""
    from bayes_modirl.inference.gamma_splines import FreeGamma
    from bayes_modirl.inference.heldout import heldout_by_trial

    out = {}
    for i, subject in enumerate(subjects):
        free = None if gamma is None else FreeGamma(gamma[0], gamma[1][i])
        held = heldout_by_trial(
            None if F is None else F[i], actions[i], trial[i], mask=mask[i], eta=eta,
            action_bias=action_bias, gamma=free,
        )  # fmt: skip
        if held is not None:
            held["method"] += "; the subject's own trials and estimate, not the population model"
        out[subject] = held
    return out


def resolve_qtables(
    steps: pd.DataFrame | str | Path,
    *,
    qtables: QTables | str | Path | None = None,
    world: WorldConfig | str | Path | None = None,
) -> QTables:
    """The Q-tables a fit of ``steps`` uses, checked against the world the steps record.

    Parameters
    ----------
    steps
        A steps table or the path of a ``steps.csv`` (whose ``steps.world.toml`` is read).
    qtables
        Q-tables, or the path of a Q-table CSV; they take precedence over any world.
    world
        A world configuration or world file.

    Returns
    -------
    QTables

    Raises
    ------
    InputError
        When the steps were recorded under another world than the one given.
    """
    if isinstance(qtables, str | Path):
        return read_qtables_csv(qtables)  # tables of any task: no world to compare
    if isinstance(world, str | Path):
        world = read_world(world)
    recorded = steps_world(steps) if isinstance(steps, str | Path) else None
    if qtables is not None:
        world = world or qtables.config
    if recorded is not None and world is not None and recorded.key() != world.key():
        raise InputError(
            f"{steps}: the steps were encoded under the world recorded in "
            f"{world_sidecar(steps).name} (modules {', '.join(recorded.module_names)}; "
            f"key {recorded.key()}), not under the world given (modules "
            f"{', '.join(world.module_names)}; key {world.key()}); encode them again with "
            "that world, or fit without --world to use the recorded one"
        )
    if qtables is not None:
        return qtables
    return load_qtables(world or recorded or WorldConfig())


def _with_world(result: StudyFit, qtables: QTables) -> StudyFit:
    """Record the fit's world (``None`` for Q-tables from a file) in the result."""
    world = None if qtables.config is None else qtables.config.to_dict()
    return dataclasses.replace(result, world=world, qtables_source=qtables.solver)


def fit(
    steps: pd.DataFrame | str | Path,
    *,
    method: str = "nuts",
    eta: float | str | None = None,
    gamma: str | float | Sequence[float] | Mapping[str, float] | None = None,
    action_bias: bool | None = None,
    seed: int = 0,
    by_subject: bool = False,
    hierarchical: bool = False,
    qtables: QTables | str | Path | None = None,
    world: WorldConfig | str | Path | None = None,
    progress: bool | None = None,
    **options: Any,
) -> StudyFit:
    """Fit module weights (and η) to encoded steps.

    Parameters
    ----------
    steps
        An encoded-steps table or the path of a ``steps.csv``.
    method
        ``"nuts"`` (default), ``"gridwalk"``, ``"mle"``, ``"paper-ml"`` (Eq. 20) or
        ``"paper-rml"`` (Eq. 24); with ``hierarchical``, ``"nuts"`` or ``"vi"`` (a
        variational approximation checked by PSIS, see
        :func:`~bayes_modirl.inference.hierarchical.run_hierarchical`; options
        ``vi_steps``, ``vi_guide``).
    eta
        A fixed inverse temperature, or ``None`` / ``"free"`` (default) to infer it.
    gamma
        The modules' discount factors (:func:`parse_gamma`): ``None`` (default) the world's;
        ``"free"`` infers one per module with a uniform prior on [0.5, 0.99] (Q-tables as
        splines in γ, :mod:`bayes_modirl.world.qgamma`; ``nuts``, and ``mle`` with Laplace
        standard errors; pooled, ``by_subject`` or ``hierarchical``, where subject γ vary
        around a population γ per group); numbers (``"0.9,0.8,0.95"``,
        ``{"walkway": 0.8}``) fit with the Q-tables of those γ. Summaries then hold
        ``gamma`` (posterior mean, sd, interval per module, or the MLE, its standard error
        and Wald interval; ``None`` when fixed).
    seed
        Seed of the samplers; the same seed gives identical draws.
    by_subject
        Fit every subject separately (one compiled sampler for all) instead of pooling.
    hierarchical
        Fit all subjects jointly with a population model (NUTS only); see
        :mod:`bayes_modirl.inference.hierarchical`.
    qtables
        Unit Q-tables, or the path of a Q-table CSV (``module, state, action, q``, any task:
        :func:`~bayes_modirl.workflow.io.read_qtables_csv`). Default: those of ``world``.
    world
        The world (a :class:`WorldConfig` or a world file) whose Q-tables to fit with.
        Default: the world recorded beside a ``steps.csv`` (``steps.world.toml``), else the
        default world. Steps recorded under another world than ``world`` are refused.
    progress
        Show progress on stderr: a bar over subjects (default: when fitting several), or
        NumPyro's per-chain bar for a hierarchical fit (default: off).
    action_bias
        Add intrinsic action preferences: one zero-sum bias per action in the logits,
        ``η Σ_n w_n Q1^(n) + b_a`` (``nuts`` and ``mle``, and hierarchical fits with subject
        biases around a population bias per group; see
        :mod:`bayes_modirl.inference.model`). Reported as ``action_bias`` in the summaries.
        ``None`` (default): on when η is free and the method's ``bias_default`` says so
        (:data:`~bayes_modirl.inference.estimators.ESTIMATORS`),
        off with a fixed η and for Gridwalk and the paper's estimators.
    **options
        The estimator's settings, as :func:`~bayes_modirl.inference.api.fit_arrays` takes
        them (``draws``, ``warmup``, ``chains``, ``proposal``, ``eta_prior``,
        ``action_bias_scale``, ...), and:

        - ``alpha``: the Dirichlet concentration of the weights' prior (default 1 = flat;
          the paper's 0.5 favours sparse weights);
        - ``delta``: Gridwalk's grid step (default 0.05);
        - ``groups``: subject → group (a mapping, a table or a ``subjects.csv``) for a
          hierarchical fit; default: the steps' ``group`` column if present, else one
          population;
        - ``population``: ``"logistic-normal"`` (default) or ``"dirichlet"``
          (hierarchical);
        - ``client``: with ``by_subject``, fit the subjects on the workers of this Dask
          client (:mod:`bayes_modirl.workflow.cluster`), with the results of a fit in this
          process (subject ``i`` has seed ``seed + i`` wherever it runs);
        - ``checkpoint``: with ``by_subject``, a folder in which each subject's fit is
          written as soon as it finishes (``.partial/``, one NetCDF file per subject named
          by a hash of its data and every setting): an interrupted run resumes where it
          stopped and gives what an uninterrupted one gives (:func:`clear_checkpoint`;
          ``fit --by-subject --out DIR``).

    Returns
    -------
    StudyFit
    """
    qtables = resolve_qtables(steps, qtables=qtables, world=world)
    steps = _read_steps(steps, qtables)
    eta_value = parse_eta(eta)
    gamma_spec = parse_gamma(gamma, qtables.modules)
    action_bias = _checked_bias(method, eta_value, action_bias, gamma_spec, hierarchical)
    qtables, gamma_tables = with_gamma(qtables, gamma_spec)
    client, checkpoint = options.pop("client", None), options.pop("checkpoint", None)
    if client is not None and not by_subject:
        raise InputError("a Dask client (--workers, --scheduler) applies to by_subject fits")
    groups = options.pop("groups", None)
    population = options.pop("population", "logistic-normal")
    if hierarchical:
        for name in ("alpha", "delta"):  # a hierarchical fit has its own population prior
            options.pop(name, None)
        groups = None if groups is None else read_groups(groups)
        result = fit_hierarchical(
            steps, qtables, groups=groups, eta=eta_value, population=population,
            action_bias=action_bias, seed=seed, progress=bool(progress),
            gamma_tables=gamma_tables, method=method, **options,
        )  # fmt: skip
        return _with_world(dataclasses.replace(result, seed=seed), qtables)
    if groups is not None:
        raise InputError("groups apply to hierarchical fits")
    common = {"method": method, "eta": eta_value, "modules": qtables.modules}
    common |= {"action_bias": action_bias, **options}
    if not by_subject:
        return _fit_pooled(steps, qtables, gamma_tables, seed, common)
    return _fit_by_subject(
        steps, qtables, gamma_tables, seed, common, checkpoint=checkpoint, client=client,
        progress=progress,
    )  # fmt: skip


def _checked_bias(
    method: str, eta: float | None, action_bias: bool | None, gamma: Any, hierarchical: bool
) -> bool:
    """Whether the fit has the action bias (``None``: the estimator's default with a free
    η), the combination checked against the estimator table."""
    from bayes_modirl.inference.estimators import ESTIMATORS, check_estimator

    known = ESTIMATORS.get(method)
    if action_bias is None:
        action_bias = eta is None and known is not None and known.bias_default
    check_estimator(
        method,
        eta_free=eta is None,
        action_bias=action_bias,
        gamma_free=gamma == "free",
        hierarchical=hierarchical,
    )
    return bool(action_bias)


def _read_steps(steps: pd.DataFrame | str | Path, qtables: QTables) -> pd.DataFrame:
    """The steps table, read from its file or validated against the Q-tables."""
    if isinstance(steps, str | Path):
        return read_steps(steps, qtables)
    return validate_steps(
        steps,
        "steps",
        modules=qtables.modules,
        n_states=qtables.n_states,
        n_actions=qtables.n_actions,
    )


def _fit_pooled(
    steps: pd.DataFrame,
    qtables: QTables,
    gamma_tables: Any,
    seed: int,
    settings: dict[str, Any],
) -> StudyFit:
    """One fit of all the steps (``fit`` without ``by_subject``)."""
    from bayes_modirl.inference import fit_arrays
    from bayes_modirl.inference.gamma_splines import FreeGamma

    everyone = steps.assign(subject="all")
    F, actions, _ = subject_arrays(everyone, qtables, ["all"])
    if gamma_tables is not None:
        states = subject_states(everyone, qtables.modules, ["all"])[0]
        settings = {**settings, "gamma": FreeGamma(gamma_tables, states)}
    res = fit_arrays(F[0], actions[0], seed=seed, trials=trial_codes(steps), **settings)
    method = settings["method"]
    return _with_world(StudyFit(method, qtables.modules, [_entry(POOLED, res)], seed=seed), qtables)


def _fit_by_subject(
    steps: pd.DataFrame,
    qtables: QTables,
    gamma_tables: Any,
    seed: int,
    settings: dict[str, Any],
    *,
    checkpoint: Path | str | None,
    client: Any,
    progress: bool | None,
) -> StudyFit:
    """One fit per subject, subject ``i`` with seed ``seed + i`` (``fit(by_subject=True)``)."""
    subjects = list(dict.fromkeys(steps["subject"]))
    F, actions, mask = subject_arrays(steps, qtables, subjects)
    trials = subject_trials(steps, subjects)
    states = [None] * len(subjects)
    if gamma_tables is not None:
        states = list(subject_states(steps, qtables.modules, subjects))
        settings = {**settings, "gamma_tables": gamma_tables}
    show = progress if progress is not None else len(subjects) > 1
    units = {
        i: (F[i], actions[i], mask[i], seed + i, states[i], trials[i]) for i in range(len(subjects))
    }
    results = map_subjects(
        _fit_subject,
        units,
        subjects,
        settings,
        shared=(settings,),
        checkpoint=checkpoint,
        client=client,
        desc=f"fitting ({settings['method']})",
        progress=show,
    )
    fits = [
        r if isinstance(r, SubjectFit) else _entry(s, r)
        for s, r in zip(subjects, results, strict=True)
    ]
    return _with_world(StudyFit(settings["method"], qtables.modules, fits, seed=seed), qtables)


def map_subjects(
    fn: Any,
    units: dict[int, tuple],
    subjects: Sequence[str],
    settings: dict[str, Any],
    *,
    shared: tuple = (),
    checkpoint: Path | str | None = None,
    client: Any = None,
    desc: str = "fitting",
    progress: bool = True,
    arrays: Any = None,
) -> list[Any]:
    """Fit every subject (``fn(*shared, *units[i])``), here or on a cluster, with checkpoints.

    With ``checkpoint``, each subject's fit that has a DataTree is written to
    ``checkpoint/.partial/`` as it finishes, named by a hash of the subject, ``settings``
    and its unit's arrays (``arrays(unit)``; default the unit's parts themselves), and the
    subjects found there are read back instead of fitted.

    Returns
    -------
    list
        One result per subject in order: a :class:`SubjectFit` for one read back, else what
        ``fn`` returned.
    """
    from bayes_modirl.workflow.cluster import map_units

    saved: dict[int, SubjectFit] = {}
    on_result = None
    if checkpoint is not None:
        data = arrays or (lambda unit: unit)
        names = {i: _checkpoint_name(subjects[i], settings, data(units[i])) for i in units}
        folder = Path(checkpoint) / PARTIAL
        for i, name in names.items():
            entry = _read_checkpoint(folder / name, subjects[i])
            if entry is not None:
                saved[i] = entry
        units = {i: u for i, u in units.items() if i not in saved}

        def on_result(i: int, res: Any) -> None:
            if getattr(res, "datatree", None) is not None:
                _write_checkpoint(folder / names[i], res)

    results = map_units(
        fn,
        units,
        shared=shared,
        client=client,
        on_result=on_result,
        desc=desc,
        unit="subject",
        progress=progress,
        initial=len(saved),
        total=len(subjects),
    )
    return [saved[i] if i in saved else results[i] for i in range(len(subjects))]


#: The folder, inside a by-subject fit's checkpoint folder, of the subjects fitted so far.
PARTIAL = ".partial"


def _checkpoint_name(subject: str, settings: dict[str, Any], unit: tuple) -> str:
    """File name of a subject's checkpoint: its name and a hash of its data and settings."""
    import hashlib

    h = hashlib.sha256(repr(sorted((k, repr(v)) for k, v in settings.items())).encode())
    for part in unit:
        h.update(b"|" + (np.asarray(part).tobytes() if part is not None else b"none"))
    return f"fit_{_safe(subject)}-{h.hexdigest()[:16]}.nc"


def _write_checkpoint(path: Path, res: Any) -> None:
    """Write one subject's fit (its DataTree, summary and wall time) atomically; the summary
    is kept as it was made (with any warnings about the data), not recomputed on reading."""
    from bayes_modirl.workflow.files import atomic_write, write_json

    atomic_write(path, lambda p: res.datatree.to_netcdf(p, engine="h5netcdf"))
    write_json(path.with_suffix(".json"), {"seconds": res.seconds, "summary": res.summary})


def _read_checkpoint(path: Path, subject: str) -> SubjectFit | None:
    """A subject's fit from its checkpoint, or ``None`` when there is none (or it is torn)."""
    import xarray as xr

    meta = path.with_suffix(".json")
    if not (path.is_file() and meta.is_file()):
        return None
    try:
        saved = json.loads(meta.read_text())
        with xr.open_datatree(path, engine="h5netcdf") as tree:
            tree = tree.load()
        return SubjectFit(subject, saved["summary"], saved["seconds"], tree)
    except (OSError, ValueError, KeyError, TypeError, json.JSONDecodeError):
        return None


def clear_checkpoint(checkpoint: Path | str) -> None:
    """Remove the subjects' checkpoints of a by-subject fit (see :func:`fit`)."""
    import shutil

    shutil.rmtree(Path(checkpoint) / PARTIAL, ignore_errors=True)


def _fit_subject(
    settings: dict[str, Any],
    F: np.ndarray,
    actions: np.ndarray,
    mask: np.ndarray,
    seed: int,
    states: np.ndarray | None = None,
    trials: np.ndarray | None = None,
) -> Any:
    """One subject of a ``by_subject`` fit: F (T, N, A), actions (T,), mask (T,) bool, for
    a free γ the module states (T, N), and the trial of each step (T,)."""
    from bayes_modirl.inference import fit_arrays
    from bayes_modirl.inference.gamma_splines import FreeGamma

    settings = dict(settings)
    tables = settings.pop("gamma_tables", None)
    extra = {} if tables is None else {"gamma": FreeGamma(tables, states)}
    return fit_arrays(F, actions, mask=mask, seed=seed, trials=trials, **settings, **extra)


def group_codes(subjects: list[str], groups: dict[str, str] | None) -> tuple[list[str], np.ndarray]:
    """The groups' labels in order of first appearance and every subject's group index,
    shape (S,); one group ``"all"`` without ``groups``.

    Raises
    ------
    InputError
        When a subject has no group.
    """
    if groups is None:
        return ["all"], np.zeros(len(subjects), int)
    missing = [s for s in subjects if s not in groups]
    if missing:
        raise InputError(f"no group given for subject {missing[0]!r}")
    labels = list(dict.fromkeys(groups[s] for s in subjects))
    return labels, np.array([labels.index(groups[s]) for s in subjects])


def load_fit(out: Path | str, *, ci_prob: float | None = None) -> StudyFit:
    """Reload a fit saved by :meth:`StudyFit.save`, with its summaries recomputed.

    The DataTrees are read from the NetCDF files and every summary (the group contrasts of
    a hierarchical fit included) is computed again from them, so a reloaded fit reproduces
    the saved ``fit.json`` (a test checks it); the seed, versions and fit times come from
    ``fit.json``.

    Parameters
    ----------
    out
        The folder given to :meth:`StudyFit.save`.
    ci_prob
        Interval probability of the summaries (default: the package's, 0.94, which is what a
        fit uses unless told otherwise).

    Returns
    -------
    StudyFit
    """
    import xarray as xr

    from bayes_modirl.inference import DEFAULT_CI_PROB, summarize, summarize_contrasts
    from bayes_modirl.inference.hierarchical import cohort_views

    out = Path(out)
    try:
        meta = json.loads((out / "fit.json").read_text())
        method, modules, entries = meta["method"], tuple(meta["modules"]), meta["fits"]
    except (OSError, json.JSONDecodeError, KeyError, TypeError) as e:
        raise InputError(f"{out / 'fit.json'}: not a saved fit ({e})") from None
    prob = ci_prob or DEFAULT_CI_PROB

    def read(name: str) -> xr.DataTree:
        path = out / name
        try:
            with xr.open_datatree(path, engine="h5netcdf") as tree:
                return tree.load()
        except (OSError, ValueError) as e:
            raise InputError(f"{path}: cannot read the saved fit ({e})") from None

    fits, datatree, contrasts = [], None, []
    if method == "sparse-hierarchical":
        from bayes_modirl.workflow.sparse import cohort_study

        datatree = read("fit.nc")
        cohort = cohort_study(datatree, ci_prob=prob)
        seconds = {e["subject"]: e["seconds"] for e in entries}
        fits = [dataclasses.replace(f, seconds=seconds.get(f.subject, 0.0)) for f in cohort.fits]
        contrasts = cohort.contrasts
    elif method.endswith("-hierarchical"):
        datatree = read("fit.nc")
        views = cohort_views(datatree)
        for e in entries:
            view = views[e["subject"]]
            fits.append(SubjectFit(e["subject"], summarize(view, ci_prob=prob), e["seconds"]))
        contrasts = summarize_contrasts(datatree, ci_prob=prob)
    else:
        for e in entries:
            subject = e["subject"]
            tree = read("fit.nc" if subject is None else f"fit_{_safe(subject)}.nc")
            fits.append(SubjectFit(subject, summarize(tree, ci_prob=prob), e["seconds"], tree))
    return StudyFit(
        method,
        modules,
        fits,
        datatree,
        seed=meta.get("seed"),
        versions=meta.get("versions") or {},
        world=meta.get("world"),
        qtables_source=meta.get("qtables"),
        contrasts=contrasts,
        not_fitted=meta.get("not_fitted") or [],
    )


def write_json_stdout(obj: Any) -> None:
    """Print exactly one JSON object on stdout."""
    sys.stdout.write(json.dumps(obj) + "\n")
    sys.stdout.flush()
