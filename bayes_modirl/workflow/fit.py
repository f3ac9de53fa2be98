"""Fitting encoded steps: one pooled fit or one fit per subject, summaries, saved results.

:func:`fit` is the package's main entry point in Python; ``bayes-modirl fit`` calls it.
Subjects fitted separately are padded to a common number of steps and masked, so a sampler
is compiled once and reused for every subject.
"""

from __future__ import annotations

import json
import sys
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from bayes_modirl.errors import InputError
from bayes_modirl.workflow.files import staged_folder
from bayes_modirl.workflow.io import read_steps, state_columns, validate_steps
from bayes_modirl.world.qtables import QTables, load_qtables

#: The ``subject`` of a fit that pools all rows.
POOLED = None


@dataclass(frozen=True)
class SubjectFit:
    """One fit: its subject (``None`` when pooled) and the inference result."""

    subject: str | None
    result: Any  # bayes_modirl.inference.FitResult (imported lazily: JAX is heavy)

    def to_json(self) -> dict[str, Any]:
        """The per-fit object of the ``--json`` schema."""
        return {
            "subject": self.subject,
            **self.result.summary,
            "seconds": round(self.result.seconds, 4),
        }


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
    """

    method: str
    modules: tuple[str, ...]
    fits: list[SubjectFit]

    def to_json(self) -> dict[str, Any]:
        """The ``--json`` object: ``{"method", "modules", "fits": [...]}``."""
        return {
            "method": self.method,
            "modules": list(self.modules),
            "fits": [f.to_json() for f in self.fits],
        }

    def summary(self) -> pd.DataFrame:
        """One row per fit and module: mean, sd, interval of the weights; η; diagnostics."""
        rows = []
        for f in self.fits:
            s = f.result.summary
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
                        "divergences": s["diagnostics"]["divergences"],
                        "n_steps": s["n_steps"],
                    }
                )
        return pd.DataFrame(rows)

    def save(self, out: Path | str) -> list[Path]:
        """Write every fit's DataTree as NetCDF and ``summary.csv`` (+ ``fit.json``) to ``out``.

        Files: ``fit.nc`` for a pooled fit, ``fit_<subject>.nc`` per subject. All are staged
        and moved into place only when complete.
        """
        out = Path(out)
        written = []
        with staged_folder(out) as stage:
            for f in self.fits:
                name = "fit.nc" if f.subject is None else f"fit_{_safe(f.subject)}.nc"
                f.result.datatree.to_netcdf(stage / name, engine="h5netcdf")
                written.append(out / name)
            self.summary().to_csv(stage / "summary.csv", index=False)
            (stage / "fit.json").write_text(json.dumps(self.to_json(), indent=2) + "\n")
        return [*written, out / "summary.csv", out / "fit.json"]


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


def fit(
    steps: pd.DataFrame | str | Path,
    *,
    method: str = "nuts",
    eta: float | str | None = None,
    alpha: float | Sequence[float] = 1.0,
    delta: float = 0.05,
    seed: int = 0,
    by_subject: bool = False,
    qtables: QTables | None = None,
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
        ``"paper-rml"`` (Eq. 24).
    eta
        A fixed inverse temperature, or ``None`` / ``"free"`` (default) to infer it.
    alpha
        Dirichlet concentration of the weights' prior (1 = flat; the paper's 0.5 favours
        sparse weights).
    delta
        Gridwalk's grid step.
    seed
        Seed of the samplers; the same seed gives identical draws.
    by_subject
        Fit every subject separately (one compiled sampler for all) instead of pooling.
    qtables
        Unit Q-tables (default: the default world's).
    progress
        Show a progress bar over subjects on stderr (default: when fitting several).
    **options
        Passed to the estimator (``draws``, ``warmup``, ``chains``, ``proposal``, ...).

    Returns
    -------
    StudyFit
    """
    from bayes_modirl.inference import fit_arrays

    qtables = qtables or load_qtables()
    cfg = qtables.config
    if isinstance(steps, str | Path):
        steps = read_steps(steps, qtables)
    else:
        steps = validate_steps(
            steps, "steps", modules=cfg.modules, n_states=cfg.n_states, n_actions=cfg.n_actions
        )
    eta_value = parse_eta(eta)
    common = dict(method=method, eta=eta_value, alpha=alpha, delta=delta, modules=cfg.modules)
    if not by_subject:
        F, actions, _ = subject_arrays(steps.assign(subject="all"), qtables, ["all"])
        res = fit_arrays(F[0], actions[0], seed=seed, **common, **options)
        return StudyFit(method, cfg.modules, [SubjectFit(POOLED, res)])

    subjects = list(dict.fromkeys(steps["subject"]))
    F, actions, mask = subject_arrays(steps, qtables, subjects)
    show = progress if progress is not None else len(subjects) > 1
    fits = []
    from tqdm.auto import tqdm

    bar = tqdm(
        subjects, desc=f"fitting ({method})", unit="subject", disable=not show, file=sys.stderr
    )
    for i, s in enumerate(bar):
        res = fit_arrays(F[i], actions[i], mask=mask[i], seed=seed + i, **common, **options)
        fits.append(SubjectFit(s, res))
    return StudyFit(method, cfg.modules, fits)


def write_json_stdout(obj: Any) -> None:
    """Print exactly one JSON object on stdout."""
    sys.stdout.write(json.dumps(obj) + "\n")
    sys.stdout.flush()
