"""The ETH crowd: which modules explain the pedestrians' steps, compared by PSIS-LOO.

Imports the ETH sequence (``bayes-modirl import ewap``), encodes it once in a world of five
modules -- ``goal`` (a walker's own destination), ``wall``, ``pedestrian`` (the nearest
other pedestrian, companions left out), ``companion`` (the nearest of its own group only)
and ``everyone`` (the nearest other pedestrian, companions included) -- and fits the pooled
steps with NUTS (η free, the action bias on) for each module set, leaving out one
pedestrian at a time (PSIS-LOO by trial: each pedestrian is one trial).

Usage (from the repository root)::

    python -m benchmarks.crowds_eth [--out out/crowds_eth.json] [--draws 1000]

docs/crowds.md holds the figures.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

import bayes_modirl as bm
from bayes_modirl.workflow.ewap import PEDESTRIAN_RADIUS, crowd_world

SETS = {
    "goal + wall": ["goal", "wall"],
    "goal + wall + pedestrian (companions left out)": ["goal", "wall", "pedestrian"],
    "goal + wall + pedestrian (companions included)": ["goal", "wall", "everyone"],
    "goal + wall + pedestrian + companion (a module of their own)": [
        "goal",
        "wall",
        "pedestrian",
        "companion",
    ],
}


def world(step_length: float) -> bm.WorldConfig:
    """The imported crowd world with the two other ways of seeing companions added."""
    base = crowd_world(step_length)
    extra = (
        bm.ObjectModule(
            "companion", objects="pedestrian", kind="avoid", companions="only",
            radius=PEDESTRIAN_RADIUS,
        ),
        bm.ObjectModule("everyone", objects="pedestrian", kind="avoid", radius=PEDESTRIAN_RADIUS),
    )  # fmt: skip
    return base.replace(modules=(*base.modules, *extra))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", type=Path, default=None, help="JSON file of the table")
    p.add_argument("--draws", type=int, default=1000)
    p.add_argument("--seed", type=int, default=0)
    args = p.parse_args()
    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        imported = bm.import_ewap(bm.ETH_DIR, folder)
        cfg = world(imported.world.step_length)
        steps, report = bm.encode_files(folder / "trajectories.csv", folder / "layout.csv", cfg)
    print(imported, report, sep="\n")
    q = bm.load_qtables(cfg)
    table, _ = bm.compare_module_sets(
        steps, q, SETS, seed=args.seed, draws=args.draws, action_bias=True
    )
    cols = ["rank", "elpd", "p", "elpd_diff", "dse", "weight", "warning"]
    table = table[[c for c in cols if c in table.columns]]
    print(f"{len(steps)} steps of {steps['subject'].nunique()} pedestrians, PSIS-LOO by pedestrian")
    print(table.round(2).to_string())
    print(f"{time.perf_counter() - start:.0f} s")
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(json.loads(table.to_json(orient="index")), indent=2))


if __name__ == "__main__":
    main()
