"""Re-execute the notebooks in ``notebooks/`` in place, at full size (``make notebooks``).

Each notebook runs in a fresh kernel of this interpreter (the ``python3`` kernel of the
environment that runs this script) with ``notebooks/`` as its working directory. The executed
notebook is written to a temporary file beside the original and renamed over it only when
every cell ran without error, so a failed run leaves the stored notebook untouched.

Usage::

    python scripts/run_notebooks.py [NOTEBOOK.ipynb ...]   # default: every notebooks/*.ipynb
"""

from __future__ import annotations

import os
import stat
import sys
import tempfile
import time
from pathlib import Path

import nbformat
from nbclient import NotebookClient
from nbclient.exceptions import CellExecutionError

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = ROOT / "notebooks"


def run(path: Path) -> float:
    """Execute one notebook in place; return its wall time in seconds."""
    nb = nbformat.read(path, as_version=4)
    client = NotebookClient(
        nb,
        kernel_name="python3",
        timeout=None,
        record_timing=False,
        resources={"metadata": {"path": str(path.parent)}},
    )
    start = time.perf_counter()
    client.execute()
    seconds = time.perf_counter() - start
    fd, tmp = tempfile.mkstemp(prefix=f".{path.stem}.", suffix=".ipynb.tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            nbformat.write(nb, f)
        os.chmod(tmp, stat.S_IMODE(path.stat().st_mode))  # mkstemp made it private
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return seconds


def main(argv: list[str]) -> int:
    os.environ.pop("BAYES_MODIRL_QUICK", None)  # full size
    paths = [Path(a).resolve() for a in argv] or sorted(NOTEBOOKS.glob("*.ipynb"))
    if not paths:
        print(f"no notebooks in {NOTEBOOKS}", file=sys.stderr)
        return 1
    failed = []
    for path in paths:
        print(f"executing {path.name} ...", file=sys.stderr, flush=True)
        try:
            seconds = run(path)
        except CellExecutionError as e:
            print(f"  FAILED, left unchanged:\n{e}", file=sys.stderr)
            failed.append(path)
            continue
        print(f"  done in {seconds:.0f} s", file=sys.stderr, flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
