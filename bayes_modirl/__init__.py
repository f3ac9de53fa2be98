"""Bayesian modular inverse reinforcement learning (Rothkopf & Ballard 2013)."""

from bayes_modirl.errors import BayesModirlError, InputError

__version__ = "0.1.0"

__all__ = ["BayesModirlError", "InputError", "__version__"]
