"""Sizes of every benchmark: the full run (``make bench``) and a small smoke run (``--quick``)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["FULL", "QUICK", "Context", "Sizes"]


@dataclass(frozen=True)
class Sizes:
    """How big each benchmark is.

    Attributes
    ----------
    chains, draws, warmup
        NUTS settings of the single-subject fits (the goals are stated for 4 x 1000).
    nuts_steps
        Steps T of the data set of the NUTS-against-PyMC comparison.
    single_steps
        Data set lengths of the warm and cold single-subject fits.
    warm_repeats
        Warm fits timed per case (after one fit that compiles).
    many_subjects, many_steps, many_draws
        The many-subjects fit: number of subjects, their range of lengths, and NUTS warm-up
        = draws per chain (the compilation count does not depend on them).
    gw_steps, gw_chains, gw_draws, gw_warmup, gw_delta, gw_reference_steps
        Gridwalk: data lengths, numbers of vectorised chains, draws and burn-in per chain,
        grid step, and steps of the NumPy reference loop.
    precision_steps
        Data lengths of the float32 / float64 log-likelihood comparison.
    hier_subjects, hier_steps, hier_chains, hier_draws, hier_warmup
        Hierarchical fits: cohort sizes, steps per subject and NUTS settings.
    demo_args
        Arguments of ``bayes-modirl demo`` for the peak-memory measurement.
    """

    chains: int = 4
    draws: int = 1000
    warmup: int = 500
    nuts_steps: int = 1200
    single_steps: tuple[int, ...] = (300, 1200)
    warm_repeats: int = 3
    many_subjects: int = 100
    many_steps: tuple[int, int] = (200, 300)
    many_draws: int = 200
    gw_steps: tuple[int, ...] = (300, 1200)
    gw_chains: tuple[int, ...] = (4, 64)
    gw_draws: int = 5000
    gw_warmup: int = 1000
    gw_delta: float = 0.05
    gw_reference_steps: int = 20_000
    precision_steps: tuple[int, ...] = (1200, 100_000)
    hier_subjects: tuple[int, ...] = (10, 50, 200)
    hier_steps: int = 1200
    hier_chains: int = 4
    hier_draws: int = 500
    hier_warmup: int = 500
    demo_args: tuple[str, ...] = ()


FULL = Sizes()
QUICK = Sizes(
    chains=2,
    draws=100,
    warmup=100,
    nuts_steps=120,
    single_steps=(60, 120),
    warm_repeats=1,
    many_subjects=4,
    many_steps=(40, 60),
    many_draws=30,
    gw_steps=(60,),
    gw_chains=(4, 16),
    gw_draws=500,
    gw_warmup=100,
    gw_delta=0.1,
    gw_reference_steps=2000,
    precision_steps=(120,),
    hier_subjects=(2, 3),
    hier_steps=40,
    hier_chains=1,
    hier_draws=30,
    hier_warmup=30,
    demo_args=("--quick",),
)


@dataclass
class Context:
    """What every benchmark gets: the sizes, a scratch folder and the PyMC interpreter.

    Attributes
    ----------
    sizes : Sizes
    workdir : pathlib.Path
        Scratch folder (data files, worker outputs, compilation caches); removed afterwards.
    pymc_python : str or None
        Python of the benchmark environment with PyMC (``.venv-bench/bin/python``); ``None``
        skips the PyMC runs.
    details : dict
        Per-benchmark numbers that do not fit the table (filled by the benchmarks, written to
        the JSON file).
    """

    sizes: Sizes
    workdir: Path
    pymc_python: str | None = None
    details: dict = field(default_factory=dict)
