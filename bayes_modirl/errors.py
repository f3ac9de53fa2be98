"""Exceptions raised by the package.

Every problem with user input is an :class:`InputError` whose message names the file,
row or column and says what was expected; the CLI prints it as one line.
"""


class BayesModirlError(Exception):
    """Base class of the package's own errors."""


class InputError(BayesModirlError, ValueError):
    """Bad user input: a file, a column, a row or an argument that is not what is expected."""


class FitError(BayesModirlError):
    """A fit that these data do not allow (no maximum, a trial that no sequence of the
    world's actions explains, ...): the message says why and what would help. Fits of
    many walkers report it per walker and go on with the others."""
