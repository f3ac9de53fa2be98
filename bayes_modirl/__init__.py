"""Bayesian modular inverse reinforcement learning (Rothkopf & Ballard 2013).

From observed walking behaviour (a path to follow, targets to approach, obstacles to avoid)
infer how much each component goal mattered to the walker, with honest uncertainty.

The public surface, by layer:

* world — :class:`WorldConfig`, :func:`load_qtables`, :class:`QTables`, :class:`Walkway`,
  :class:`Layout`, :func:`sample_layout`, :func:`simulate` (array level);
* workflow — :func:`simulate_study`, :func:`write_study`, :func:`read_steps`,
  :func:`write_steps`, :func:`steps_arrays`, :func:`plot_value_functions`,
  :func:`plot_trajectories`.
"""

from bayes_modirl._version import __version__
from bayes_modirl.errors import BayesModirlError, InputError
from bayes_modirl.workflow.io import (
    read_layout,
    read_steps,
    read_trajectories,
    steps_arrays,
    write_qtables_csv,
    write_steps,
)
from bayes_modirl.workflow.plots import plot_trajectories, plot_value_functions
from bayes_modirl.workflow.simulate import Study, parse_weights, simulate_study, write_study
from bayes_modirl.world.config import MODULES, WorldConfig
from bayes_modirl.world.geometry import Walkway
from bayes_modirl.world.layout import Layout, sample_layout
from bayes_modirl.world.qtables import QTables, compute_qtables, load_qtables
from bayes_modirl.world.walker import Episodes, simulate

__all__ = [
    "MODULES",
    "BayesModirlError",
    "Episodes",
    "InputError",
    "Layout",
    "QTables",
    "Study",
    "Walkway",
    "WorldConfig",
    "__version__",
    "compute_qtables",
    "load_qtables",
    "parse_weights",
    "plot_trajectories",
    "plot_value_functions",
    "read_layout",
    "read_steps",
    "read_trajectories",
    "sample_layout",
    "simulate",
    "simulate_study",
    "steps_arrays",
    "write_qtables_csv",
    "write_steps",
    "write_study",
]
