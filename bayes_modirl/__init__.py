"""Bayesian modular inverse reinforcement learning (Rothkopf & Ballard 2013).

From observed walking behaviour (a path to follow, targets to approach, obstacles to avoid)
infer how much each component goal mattered to the walker, with honest uncertainty.

The public surface, by layer:

* world — :class:`WorldConfig`, world files (:func:`read_world`, :func:`world_toml`), the
  modules (:class:`Module`, :class:`ObjectModule`, :class:`WalkwayModule`, :class:`Scene`,
  :func:`register_module`), :func:`load_qtables`, :class:`QTables`, :class:`Walkway`,
  :class:`Layout`, :func:`sample_layout`, :func:`simulate` (array level), Q-tables as
  functions of the discount factors (:func:`gamma_qtables`, :class:`GammaQTables`);
* workflow — :data:`EXAMPLE_DIR` (the bundled example study), :data:`ETH_DIR` and
  :func:`import_ewap` (a real crowd recording, and its import), :func:`simulate_study`,
  :func:`write_study`, :func:`read_steps`, :func:`write_steps`, :func:`steps_world`,
  :func:`steps_arrays`, :func:`read_qtables_csv`, :func:`write_qtables_csv`,
  :func:`encode_files`, :func:`encode_study`, :func:`check_recording` (a data report),
  :func:`tracker_recording` (simulated walks as a head tracker records them, :class:`Tracker`),
  :func:`fit` (pooled, per subject or hierarchical), :func:`fit_sparse` (sparse recordings,
  the decisions between samples summed out), :func:`load_fit`, :func:`compare_module_sets`,
  :func:`log_likelihood_by_trial` (for PSIS-LOO by trial),
  :func:`compare_gamma` (fixed against free discount factors),
  :func:`predict_walks`, :func:`posterior_draws`, :func:`posterior_action_bias`,
  :func:`action_frequency_check`,
  :func:`reproduce` (the paper's figures), :func:`compare_samplers` (Gridwalk against NUTS),
  and the plots :func:`plot_value_functions`, :func:`plot_trajectories`, :func:`plot_forest`,
  :func:`plot_simplex`, :func:`plot_group_difference`, :func:`plot_action_frequencies`,
  :func:`plot_horizons`, :func:`plot_explain` (a trial step by step, from
  :meth:`StudyFit.explain`).

The array-level inference layer is :mod:`bayes_modirl.inference` (imported on first use:
JAX starts only when something is fitted).
"""

from bayes_modirl._version import __version__
from bayes_modirl.errors import BayesModirlError, InputError
from bayes_modirl.workflow.check import CheckReport, check_recording
from bayes_modirl.workflow.compare import (
    compare_gamma,
    compare_module_sets,
    log_likelihood_by_trial,
)
from bayes_modirl.workflow.encode import EncodingReport, encode_files, encode_study
from bayes_modirl.workflow.ewap import ETH_DIR, EwapImport, import_ewap
from bayes_modirl.workflow.example import EXAMPLE_DIR
from bayes_modirl.workflow.experiments import EXPERIMENTS, FIGURES, FigureRun, reproduce
from bayes_modirl.workflow.explain import plot_explain
from bayes_modirl.workflow.fit import StudyFit, SubjectFit, fit, load_fit
from bayes_modirl.workflow.io import (
    read_layout,
    read_qtables_csv,
    read_steps,
    read_trajectories,
    steps_arrays,
    steps_world,
    write_qtables_csv,
    write_steps,
)
from bayes_modirl.workflow.plots import plot_trajectories, plot_value_functions
from bayes_modirl.workflow.predict import (
    action_frequency_check,
    plot_action_frequencies,
    posterior_action_bias,
    posterior_draws,
    predict_walks,
)
from bayes_modirl.workflow.report import (
    plot_forest,
    plot_group_difference,
    plot_horizons,
    plot_simplex,
)
from bayes_modirl.workflow.sampler_comparison import (
    compare_samplers,
    extra_module_data,
    plot_sampler_comparison,
)
from bayes_modirl.workflow.simulate import (
    Study,
    parse_weights,
    simulate_in_crowd,
    simulate_study,
    tracker_recording,
    write_study,
)
from bayes_modirl.workflow.sparse import fit_sparse
from bayes_modirl.world.config import MODULES, WorldConfig
from bayes_modirl.world.geometry import Walkway
from bayes_modirl.world.layout import Layout, Tracks, sample_layout
from bayes_modirl.world.modules import (
    Module,
    ObjectModule,
    Scene,
    WalkwayModule,
    register_module,
)
from bayes_modirl.world.qgamma import GammaQTables, gamma_qtables
from bayes_modirl.world.qtables import QTables, compute_qtables, load_qtables
from bayes_modirl.world.tracker import Tracker
from bayes_modirl.world.walker import Episodes, simulate
from bayes_modirl.world.worldfile import read_world, world_toml

__all__ = [
    "ETH_DIR",
    "EXAMPLE_DIR",
    "EXPERIMENTS",
    "FIGURES",
    "MODULES",
    "BayesModirlError",
    "CheckReport",
    "EncodingReport",
    "Episodes",
    "EwapImport",
    "FigureRun",
    "GammaQTables",
    "InputError",
    "Layout",
    "Module",
    "ObjectModule",
    "QTables",
    "Scene",
    "Study",
    "StudyFit",
    "SubjectFit",
    "Tracker",
    "Tracks",
    "Walkway",
    "WalkwayModule",
    "WorldConfig",
    "__version__",
    "action_frequency_check",
    "check_recording",
    "compare_gamma",
    "compare_module_sets",
    "compare_samplers",
    "compute_qtables",
    "encode_files",
    "encode_study",
    "extra_module_data",
    "fit",
    "fit_sparse",
    "gamma_qtables",
    "import_ewap",
    "load_fit",
    "load_qtables",
    "log_likelihood_by_trial",
    "parse_weights",
    "plot_action_frequencies",
    "plot_explain",
    "plot_forest",
    "plot_group_difference",
    "plot_horizons",
    "plot_sampler_comparison",
    "plot_simplex",
    "plot_trajectories",
    "plot_value_functions",
    "posterior_action_bias",
    "posterior_draws",
    "predict_walks",
    "read_layout",
    "read_qtables_csv",
    "read_steps",
    "read_trajectories",
    "read_world",
    "register_module",
    "reproduce",
    "sample_layout",
    "simulate",
    "simulate_in_crowd",
    "simulate_study",
    "steps_arrays",
    "steps_world",
    "tracker_recording",
    "world_toml",
    "write_qtables_csv",
    "write_steps",
    "write_study",
]
