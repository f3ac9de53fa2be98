"""What the benchmarks ran on: processor, cores, memory, JAX devices, package versions."""

from __future__ import annotations

import os
import platform
import subprocess
import sys
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

__all__ = ["describe_machine", "load_average", "versions"]

PACKAGES = ("bayes_modirl", "jax", "jaxlib", "numpyro", "numpy", "scipy", "arviz", "xarray")
ROOT = Path(__file__).resolve().parent.parent


def versions(packages: tuple[str, ...] = PACKAGES) -> dict[str, str]:
    """Installed versions of ``packages`` in this interpreter, and Python's."""
    out = {"python": platform.python_version()}
    for p in packages:
        try:
            out[p] = version(p)
        except PackageNotFoundError:
            out[p] = "not installed"
    return out


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _memory_gib() -> float | None:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                return round(int(line.split()[1]) / 2**20, 1)
    except OSError:
        pass
    return None


def load_average() -> list[float] | None:
    """1, 5 and 15 minute load averages (other users' work shows here), if known."""
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:
        return None


def _git() -> dict[str, Any]:
    def git(*args: str) -> str:
        return subprocess.run(
            ["git", *args], cwd=ROOT, capture_output=True, text=True, check=True
        ).stdout.strip()

    try:
        return {"commit": git("rev-parse", "HEAD"), "dirty": bool(git("status", "--porcelain"))}
    except (OSError, subprocess.CalledProcessError):
        return {"commit": None, "dirty": None}


def _other_versions(python: str | None) -> dict[str, str] | None:
    """PyMC's and PyTensor's versions in the benchmark environment ``python``."""
    if python is None:
        return None
    code = (
        "import json, platform; from importlib.metadata import version as v; "
        "print(json.dumps({'python': platform.python_version(), "
        "**{p: v(p) for p in ('pymc', 'pytensor', 'numpy', 'scipy')}}))"
    )
    try:
        out = subprocess.run([python, "-c", code], capture_output=True, text=True, check=True)
    except (OSError, subprocess.CalledProcessError):
        return None
    import json

    return json.loads(out.stdout)


def describe_machine(pymc_python: str | None = None) -> dict[str, Any]:
    """A JSON-ready description of the machine and the software under test.

    Parameters
    ----------
    pymc_python : str, optional
        Interpreter of the benchmark environment that has PyMC.
    """
    import jax

    affinity = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else None
    return {
        "cpu": _cpu_model(),
        "cores": os.cpu_count(),
        "cores_usable": affinity,
        "memory_gib": _memory_gib(),
        "os": platform.platform(),
        "jax_backend": jax.default_backend(),
        "jax_devices": [str(d) for d in jax.devices()],
        "device_kinds": sorted({d.device_kind for d in jax.devices()}),
        "x64": bool(jax.config.jax_enable_x64),
        "versions": versions(),
        "benchmark_env": _other_versions(pymc_python),
        "git": _git(),
        "python_executable": sys.executable,
        "load_average_start": load_average(),
    }
