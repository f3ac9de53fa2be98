"""Inference: likelihood, NumPyro model, NUTS, Gridwalk, variational inference, point
estimators, summaries.

Pure functions over arrays: a feature tensor ``F`` of shape (T, N, A) with
``F[t, n, a] = Q1^(n)(s_t^(n), a)``, observed actions of shape (T,) and an optional mask.
"""

from bayes_modirl.inference._validate import DEFAULT_MODULES
from bayes_modirl.inference.api import METHODS, FitResult, fit_arrays
from bayes_modirl.inference.compilation import enable_compilation_cache
from bayes_modirl.inference.diagnostics import SamplerWarning, sampler_diagnostics
from bayes_modirl.inference.estimators import ESTIMATORS, Estimator, check_estimator
from bayes_modirl.inference.fit_quality import FitQualityWarning, fit_quality
from bayes_modirl.inference.gamma_splines import FreeGamma
from bayes_modirl.inference.gridwalk import (
    GridPosterior,
    GridwalkInfo,
    GridwalkState,
    build_kernel,
    grid_counts,
    grid_index,
    grid_log_prior,
    grid_posterior,
    grid_units,
    gridwalk_arguments,
    init,
    run_gridwalk,
    simplex_grid,
)
from bayes_modirl.inference.identifiability import (
    IdentifiabilityWarning,
    identifiability_problems,
)
from bayes_modirl.inference.latent import (
    LatentArrays,
    fit_latent_map,
    laplace_draws,
    latent_arrays,
    latent_log_likelihood,
    latent_model,
    sample_latent,
)
from bayes_modirl.inference.likelihood import (
    action_log_probs,
    action_logits,
    counts_log_likelihood,
    log_likelihood,
    pointwise_log_likelihood,
    simulate_actions,
)
from bayes_modirl.inference.mle import fit_mle
from bayes_modirl.inference.model import ETA_PRIOR, FactorisedSoftmax, modirl_model
from bayes_modirl.inference.nuts import nuts_arguments, run_nuts
from bayes_modirl.inference.nuts_core import compile_nuts
from bayes_modirl.inference.paper_ml import PAPER_LAMBDA2, fit_paper_ml
from bayes_modirl.inference.point import PointEstimate
from bayes_modirl.inference.sufficient import Collapsed, collapse
from bayes_modirl.inference.summary import DEFAULT_CI_PROB, summarize, summarize_contrasts
from bayes_modirl.inference.tracking import (
    TrackingArrays,
    tracking_arrays,
    tracking_log_likelihood,
)
from bayes_modirl.inference.vi import KHAT_WARN, sample_vi, vi_problems

__all__ = [
    "DEFAULT_CI_PROB",
    "DEFAULT_MODULES",
    "ESTIMATORS",
    "ETA_PRIOR",
    "KHAT_WARN",
    "METHODS",
    "PAPER_LAMBDA2",
    "Collapsed",
    "Estimator",
    "FactorisedSoftmax",
    "FitQualityWarning",
    "FitResult",
    "FreeGamma",
    "GridPosterior",
    "GridwalkInfo",
    "GridwalkState",
    "IdentifiabilityWarning",
    "LatentArrays",
    "PointEstimate",
    "SamplerWarning",
    "TrackingArrays",
    "action_log_probs",
    "action_logits",
    "build_kernel",
    "check_estimator",
    "collapse",
    "compile_nuts",
    "counts_log_likelihood",
    "enable_compilation_cache",
    "fit_arrays",
    "fit_latent_map",
    "fit_mle",
    "fit_paper_ml",
    "fit_quality",
    "grid_counts",
    "grid_index",
    "grid_log_prior",
    "grid_posterior",
    "grid_units",
    "gridwalk_arguments",
    "identifiability_problems",
    "init",
    "laplace_draws",
    "latent_arrays",
    "latent_log_likelihood",
    "latent_model",
    "log_likelihood",
    "modirl_model",
    "nuts_arguments",
    "pointwise_log_likelihood",
    "run_gridwalk",
    "run_nuts",
    "sample_latent",
    "sample_vi",
    "sampler_diagnostics",
    "simplex_grid",
    "simulate_actions",
    "summarize",
    "summarize_contrasts",
    "tracking_arrays",
    "tracking_log_likelihood",
    "vi_problems",
]
