"""Benchmark results: one row per figure, printed as a table and written as JSON."""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, TextIO

from bayes_modirl.workflow.files import atomic_write

__all__ = ["Result", "format_markdown", "format_table", "write_json"]


@dataclass(frozen=True)
class Result:
    """One measured figure.

    Attributes
    ----------
    group : str
        The benchmark it belongs to (``"nuts-vs-pymc"``, ``"gridwalk"``, ...).
    case : str
        What was measured, in words (``"warm ESS/s ratio, package / PyMC"``).
    value : float or None
        The figure (``None`` if the case was skipped).
    unit : str
        Its unit (``"s"``, ``"ESS/s"``, ``"x"``, ``"MiB"``, ...).
    goal : str, optional
        The goal it is held against (``">= 3"``, ``"<= 1"``); checked by :attr:`met`.
    note : str
        Settings or caveats worth printing next to it.
    """

    group: str
    case: str
    value: float | None
    unit: str
    goal: str | None = None
    note: str = ""

    @property
    def met(self) -> bool | None:
        """Whether :attr:`value` meets :attr:`goal` (``None`` without a goal or a value)."""
        if self.goal is None or self.value is None or not math.isfinite(self.value):
            return None
        op, bound = self.goal.split()
        bound_value = float(bound)
        checks = {
            ">=": self.value >= bound_value,
            "<=": self.value <= bound_value,
            "==": self.value == bound_value,
            "<": self.value < bound_value,
        }
        return checks[op]

    def to_json(self) -> dict[str, Any]:
        """The row as a JSON object, with ``met``."""
        return {**asdict(self), "met": self.met}


def _number(x: float | None) -> str:
    if x is None or not math.isfinite(x):
        return "-"
    if x == 0 or 0.01 <= abs(x) < 1e6:
        return f"{x:,.3g}" if abs(x) < 100 else f"{x:,.0f}"
    return f"{x:.3g}"


def format_table(results: Iterable[Result], out: TextIO) -> None:
    """Print ``results`` as an aligned table: group, case, value, unit, goal, met, note."""
    rows = [
        (
            r.group,
            r.case,
            _number(r.value),
            r.unit,
            r.goal or "",
            {True: "met", False: "NOT MET", None: ""}[r.met],
            r.note,
        )
        for r in results
    ]
    header = ("benchmark", "case", "value", "unit", "goal", "", "note")
    widths = [max(len(row[i]) for row in [header, *rows]) for i in range(len(header))]
    right = {2}
    for k, row in enumerate([header, *rows]):
        cells = [
            c.rjust(w) if i in right else c.ljust(w)
            for i, (c, w) in enumerate(zip(row, widths, strict=True))
        ]
        print("  ".join(cells).rstrip(), file=out)
        if k == 0:
            print("  ".join("-" * w for w in widths), file=out)


def format_markdown(rows: Iterable[dict[str, Any]], out: TextIO) -> None:
    """Print result rows of a JSON file (``Result.to_json`` objects) as one Markdown table per
    benchmark, for docs/performance.md."""
    by_group: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        by_group.setdefault(r["group"], []).append(r)
    for group, items in by_group.items():
        print(f"\n`{group}`\n", file=out)
        print("| case | value | unit | goal | met | note |", file=out)
        print("| --- | ---: | --- | --- | --- | --- |", file=out)
        for r in items:
            met = {True: "met", False: "**not met**", None: ""}[r["met"]]
            cells = [r["case"], _number(r["value"]), r["unit"], r["goal"] or "", met, r["note"]]
            print("| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |", file=out)


def write_json(path: Path | str, payload: dict[str, Any]) -> Path:
    """Write ``payload`` (machine, settings, results, details) as indented JSON, atomically."""

    def write(tmp: Path) -> None:
        tmp.write_text(json.dumps(payload, indent=1, default=_default) + "\n")

    return atomic_write(path, write)


def _default(x: Any) -> Any:
    import numpy as np

    if isinstance(x, np.generic):
        return x.item()
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, Path):
        return str(x)
    raise TypeError(f"cannot write {type(x).__name__} as JSON")
