"""Provenance of results: the versions of the package and of the libraries that compute them.

Every output file of the package records :func:`package_versions` (DataTree attributes carry
their own subset, see :func:`bayes_modirl.inference._datatree.fit_attrs`), so a result can be
traced to the code that made it. Seeds are recorded by the code that uses them.
"""

from __future__ import annotations

import importlib.metadata
import platform

from bayes_modirl._version import __version__

__all__ = ["DEPENDENCIES", "package_versions"]

DEPENDENCIES: tuple[str, ...] = (
    "numpy",
    "scipy",
    "pandas",
    "jax",
    "jaxlib",
    "numpyro",
    "arviz",
    "arviz-base",
    "arviz-stats",
    "xarray",
)
"""Libraries whose versions are recorded (those that affect numbers the package reports)."""


def package_versions() -> dict[str, str]:
    """Versions of Python, bayes_modirl and :data:`DEPENDENCIES`.

    Returns
    -------
    dict of str to str
        ``{"python": "3.12.4", "bayes_modirl": "0.1.0", "numpy": ..., ...}``; a library that
        is not installed is reported as ``"not installed"``.
    """
    versions = {"python": platform.python_version(), "bayes_modirl": __version__}
    for name in DEPENDENCIES:
        try:
            versions[name] = importlib.metadata.version(name)
        except importlib.metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return versions
