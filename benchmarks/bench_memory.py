"""Peak resident memory of ``bayes-modirl demo`` (the package's main job), as its own process.

Two figures: the demo process's own peak (``VmHWM``) and the peak of its memory summed with
that of the worker processes it starts (hierarchical chains may run in workers).
"""

from __future__ import annotations

import sys

from benchmarks.config import Context
from benchmarks.measure import run_process
from benchmarks.report import Result

__all__ = ["GROUP", "run"]

GROUP = "memory"


def run(ctx: Context) -> list[Result]:
    """Run the demo into a scratch folder; its peak RSS and wall time."""
    out = ctx.workdir / "demo-report"
    cmd = [sys.executable, "-m", "bayes_modirl", "demo", "--out", str(out), *ctx.sizes.demo_args]
    proc = run_process(cmd)
    args = " ".join(ctx.sizes.demo_args) or "default settings"
    ctx.details[GROUP] = {
        "command": cmd[2:],
        "wall": proc.wall,
        "cpu": proc.cpu,
        "max_rss_mib": proc.max_rss_mib,
        "tree_rss_mib": proc.tree_rss_mib,
    }
    return [
        Result(GROUP, f"bayes-modirl demo ({args}): peak RSS", proc.max_rss_mib, "MiB"),
        Result(
            GROUP,
            f"bayes-modirl demo ({args}): peak RSS with worker processes",
            proc.tree_rss_mib,
            "MiB",
            note="sum over the process tree",
        ),
        Result(GROUP, f"bayes-modirl demo ({args}): wall time", proc.wall, "s"),
    ]
