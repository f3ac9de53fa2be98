"""Fitting sparse recordings without encoding them: the decisions between samples summed out.

:func:`fit_sparse` takes raw trajectories and layouts (tables or CSV paths) of recordings
that sample less often than the walker steps (a few Hz), and fits the module weights, η and
optionally the action bias with the likelihood of :mod:`bayes_modirl.inference.latent`,
which sums over the actions between two samples instead of inventing them
(``docs/real_recordings.md``, "Sparse recordings").

Per trial, the model's steps are equal in time from the first sample to the last, as many
as the path has step lengths (:func:`~bayes_modirl.world.kinematics.path_steps`); the
offset of the heading lattice is estimated by maximum likelihood (a profile over
:data:`N_OFFSETS` offsets at a pilot estimate of the parameters, twice). The emission's
spread ``sigma`` is fixed (:data:`SIGMA`, the head's gait sway plus noise): with the
decisions free, the likelihood explains the sway by extra turns when ``sigma`` is
estimated, and η comes out low.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from bayes_modirl.errors import InputError
from bayes_modirl.workflow.encode import layouts_from_table
from bayes_modirl.workflow.io import read_layout, read_trajectories
from bayes_modirl.world.config import WorldConfig
from bayes_modirl.world.kinematics import path_steps, usable_times
from bayes_modirl.world.qtables import QTables, load_qtables
from bayes_modirl.world.sparse import Candidates, candidate_sequences, lattice_unit

if TYPE_CHECKING:
    from bayes_modirl.inference.latent import LatentArrays

__all__ = ["N_OFFSETS", "SIGMA", "SparseTrial", "fit_sparse", "sparse_trials"]

#: Default spread (m) of a recorded position about the walker's: gait sway of 2-3 cm.
SIGMA = 0.035

#: Lattice offsets tried per trial (evenly over one unit of turn).
N_OFFSETS = 12

CI_PROB = 0.94


class SparseTrial:
    """One trial's samples and layout, with its step count and lattice offset."""

    def __init__(
        self, subject: str, trial: str, t: np.ndarray, xy: np.ndarray, layout: Any, cfg: WorldConfig
    ) -> None:
        self.subject, self.trial, self.t, self.xy, self.layout = subject, trial, t, xy, layout
        self.n_steps = max(round(path_steps(t, xy, cfg.step_length)), 2)
        self.offset = 0.0

    def candidates(self, cfg: WorldConfig, offset: float | None = None) -> Candidates:
        """The trial's candidate sequences at its (or the given) lattice offset."""
        off = self.offset if offset is None else offset
        return candidate_sequences(self.t, self.xy, self.layout, cfg, self.n_steps, off)


def sparse_trials(
    trajectories: pd.DataFrame | str | Path,
    layout: pd.DataFrame | str | Path,
    cfg: WorldConfig,
) -> list[SparseTrial]:
    """The trials of a recording, validated, in file order.

    Raises
    ------
    InputError
        A trial without usable sample times, or without a layout.
    """
    where = str(trajectories) if not isinstance(trajectories, pd.DataFrame) else "trajectories"
    traj = (
        trajectories if isinstance(trajectories, pd.DataFrame) else read_trajectories(trajectories)
    )
    lay = layout if isinstance(layout, pd.DataFrame) else read_layout(layout)
    layouts = layouts_from_table(lay, "layout", cfg)
    per_subject = "subject" in lay.columns
    trials = []
    for (subject, trial), g in traj.groupby(["subject", "trial"], sort=False):
        g = g.dropna(subset=["x", "y"])
        name = f"{where}: subject {subject}, trial {trial}"
        t = g["t"].to_numpy(float) if "t" in g.columns else None
        if not usable_times(t):
            raise InputError(f"{name}: sparse fitting needs a 't' column of increasing times")
        key = (str(subject), str(trial)) if per_subject else (str(trial),)
        match = [k for k in layouts if tuple(map(str, k)) == key]
        if not match:
            raise InputError(f"layout: no layout for subject {subject}, trial {trial}")
        trials.append(
            SparseTrial(
                str(subject), str(trial), t, g[["x", "y"]].to_numpy(float), layouts[match[0]], cfg
            )
        )
    if not trials:
        raise InputError(f"{where}: no trials")
    return trials


def _arrays(trials: list[SparseTrial], cfg: WorldConfig, q: QTables) -> LatentArrays:
    from bayes_modirl.inference.latent import latent_arrays

    return latent_arrays([tr.candidates(cfg) for tr in trials], q.features)


def _profile_offsets(
    trials: list[SparseTrial], cfg: WorldConfig, q: QTables, est: dict[str, Any], sigma: float
) -> None:
    """Set each trial's lattice offset to the best of :data:`N_OFFSETS` at ``est``."""
    from bayes_modirl.inference.latent import latent_arrays, latent_log_likelihood

    unit, _ = lattice_unit(cfg)
    grid = np.arange(N_OFFSETS) * unit / N_OFFSETS
    bias = est.get("action_bias")
    for tr in trials:
        ll = [
            float(
                latent_log_likelihood(
                    latent_arrays([tr.candidates(cfg, off)], q.features),
                    est["w"],
                    est["eta"],
                    bias,
                    sigma,
                )
            )
            for off in grid
        ]
        tr.offset = float(grid[int(np.argmax(ll))])


def fit_sparse(
    trajectories: pd.DataFrame | str | Path,
    layout: pd.DataFrame | str | Path,
    *,
    method: str = "nuts",
    world: WorldConfig | None = None,
    qtables: QTables | None = None,
    sigma: float = SIGMA,
    action_bias: bool = True,
    alpha: float = 1.0,
    draws: int = 500,
    warmup: int = 500,
    chains: int = 2,
    seed: int = 0,
    progress: bool = False,
    offsets: list[float] | None = None,
) -> dict[str, Any]:
    """Fit one walker's sparse recordings with the decisions between samples summed out.

    Parameters
    ----------
    trajectories, layout
        Tables (or CSV paths) in the package's formats; ``trajectories`` needs ``t``. All
        trials are fitted together (one walker).
    method
        ``"nuts"`` (posterior) or ``"mle"`` (maximum likelihood).
    world, qtables
        World configuration and its unit Q-tables (default: the package's world).
    sigma
        Spread (m) of a recorded position about the walker's.
    action_bias
        Whether to fit intrinsic action preferences (zero-sum normal, scale 1 nat).
    alpha
        Dirichlet concentration of the weights' prior.
    draws, warmup, chains, seed, progress
        NUTS settings.
    offsets
        The heading lattice's offset (rad) per trial, when known (a simulated walker's
        initial heading); ``None``: estimated.

    Returns
    -------
    dict
        ``method``, ``modules``, ``n_steps``, ``n_intervals``, ``weights`` (``mean``,
        ``sd``, ``hdi_low``, ``hdi_high``; point estimates for ``"mle"``), ``eta``,
        ``action_bias`` (or ``None``), ``diagnostics`` (NUTS), ``trials`` (per trial:
        ``n_steps`` and the lattice ``offset_deg``), ``sigma``, ``seconds``.
    """
    from bayes_modirl.inference.latent import fit_latent_map

    if method not in ("nuts", "mle"):
        raise InputError(f"method must be 'nuts' or 'mle', got {method!r}")
    start = time.perf_counter()
    cfg = world or WorldConfig()
    q = qtables or load_qtables(cfg)
    trials = sparse_trials(trajectories, layout, cfg)
    if offsets is not None:
        if len(offsets) != len(trials):
            raise InputError(f"offsets: {len(offsets)} given for {len(trials)} trials")
        for tr, off in zip(trials, offsets, strict=True):
            tr.offset = float(off)
    arrays = _arrays(trials, cfg, q)
    est = fit_latent_map(arrays, bias=action_bias, sigma=sigma)
    for _ in range(0 if offsets is not None else 2):
        _profile_offsets(trials, cfg, q, est, sigma)
        arrays = _arrays(trials, cfg, q)
        est = fit_latent_map(arrays, bias=action_bias, sigma=sigma, start=est)
    modules = tuple(cfg.module_names)
    out: dict[str, Any] = {
        "method": method,
        "modules": list(modules),
        "n_steps": arrays.n_steps,
        "n_intervals": arrays.n_intervals,
        "sigma": sigma,
        "trials": [
            {
                "subject": tr.subject,
                "trial": tr.trial,
                "n_steps": tr.n_steps,
                "offset_deg": float(np.rad2deg(tr.offset)),
            }
            for tr in trials
        ],
    }
    if method == "mle":
        b = est["action_bias"]
        out |= {
            "weights": {"mean": est["w"].tolist()},
            "eta": {"mean": est["eta"]},
            "action_bias": None if b is None else {"mean": b.tolist()},
            "log_likelihood": est["log_likelihood"],
            "diagnostics": None,
        }
    else:
        import arviz_base

        from bayes_modirl.inference.diagnostics import sampler_diagnostics
        from bayes_modirl.inference.latent import sample_latent
        from bayes_modirl.inference.model import ACTION_BIAS_SCALE
        from bayes_modirl.inference.summary import _posterior_moments

        mcmc = sample_latent(
            arrays,
            np.full(len(modules), alpha),
            draws=draws,
            warmup=warmup,
            chains=chains,
            seed=seed,
            bias_scale=ACTION_BIAS_SCALE if action_bias else None,
            sigma=sigma,
            progress=progress,
        )
        samples = {k: np.asarray(v) for k, v in mcmc.get_samples(group_by_chain=True).items()}
        stats = {"diverging": np.asarray(mcmc.get_extra_fields(group_by_chain=True)["diverging"])}
        dt = arviz_base.from_dict(
            {"posterior": samples, "sample_stats": stats},
            dims={"w": ["module"], "action_bias": ["action"]},
            coords={"module": list(modules)},
        )
        out |= {
            "weights": _posterior_moments(dt, "w", CI_PROB),
            "eta": {k: v[0] for k, v in _posterior_moments(dt, "eta", CI_PROB).items()},
            "action_bias": _posterior_moments(dt, "action_bias", CI_PROB) if action_bias else None,
            "diagnostics": sampler_diagnostics(dt, ["w", "eta"]),
        }
    out["seconds"] = time.perf_counter() - start
    return out
