"""Run every benchmark, print one table and write the figures with the machine as JSON.

Usage (from the repository root; ``make bench`` runs the first form)::

    python benchmarks/run.py [--out benchmarks/results.json] [--pymc-python .venv-bench/bin/python]
    python benchmarks/run.py --quick --out /tmp/quick.json      # a small smoke run
    python benchmarks/run.py --only gridwalk,float32            # some benchmarks only

Benchmarks, in the order they run (hierarchical fits and the demo's memory last):

- ``gridwalk``: steps/s of vectorised Gridwalk chains against a NumPy loop of Algorithm 1;
- ``float32``: float32 against float64 (log-likelihood error, posterior, speed);
- ``nuts-vs-pymc``: NUTS ESS/s against PyMC, cold processes and warm fits;
- ``single-fit``: warm and cold single-subject fits, breakdown, compilations over subjects;
- ``nuts-profile``: what fewer leapfrog steps, a cheaper gradient or fewer rows would buy;
- ``hierarchical``: hierarchical fit time against the number of subjects;
- ``memory``: peak memory of ``bayes-modirl demo``.

JAX chooses the device (a GPU when one is present). The JSON file has ``runs`` (for each
run: the command, the sizes and the machine -- processor, cores, memory, JAX devices,
package versions, git commit, load average before and after, since the machine may be
shared), ``results`` (the table's rows, each with the index of its run) and ``details``
(per-benchmark numbers behind the rows). ``--merge`` replaces only the benchmarks run now
in an existing file. The file is rewritten after every benchmark, so an interrupted run
keeps what it finished. docs/performance.md explains each figure.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import sys
import tempfile
import traceback
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from benchmarks import (  # noqa: E402
    bench_gridwalk,
    bench_hierarchical,
    bench_memory,
    bench_nuts,
    bench_precision,
    bench_profile,
    bench_single,
)
from benchmarks.config import FULL, QUICK, Context  # noqa: E402
from benchmarks.machine import describe_machine, load_average  # noqa: E402
from benchmarks.report import Result, format_markdown, format_table, write_json  # noqa: E402

BENCHMARKS = {
    m.GROUP: m.run
    for m in (
        bench_gridwalk,
        bench_precision,
        bench_nuts,
        bench_single,
        bench_profile,
        bench_hierarchical,
        bench_memory,
    )
}
DEFAULT_OUT = ROOT / "benchmarks" / "results.json"
DEFAULT_PYMC = ROOT / ".venv-bench" / "bin" / "python"


def _names(text: str) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    unknown = [n for n in names if n not in BENCHMARKS]
    if unknown:
        raise argparse.ArgumentTypeError(
            f"unknown benchmark {unknown[0]!r}; choose from {', '.join(BENCHMARKS)}"
        )
    return names


def _combine(previous: dict | None, this_run: dict, results: list[Result], details: dict) -> dict:
    """The JSON payload: this run's rows, plus those of ``previous`` for other benchmarks."""
    done = set(this_run["benchmarks"])
    runs, rows, kept_details = [], [], {}
    if previous is not None:
        index = {i: r for i, r in enumerate(previous["runs"]) if set(r["benchmarks"]) - done}
        renumber = {i: k for k, i in enumerate(index)}
        runs = list(index.values())
        rows = [
            {**r, "run": renumber[r["run"]]}
            for r in previous["results"]
            if r["group"] not in done and r["run"] in renumber
        ]
        kept_details = {k: v for k, v in previous["details"].items() if k not in done}
    rows += [{**r.to_json(), "run": len(runs)} for r in results]
    order = list(BENCHMARKS)
    rows.sort(key=lambda r: order.index(r["group"]) if r["group"] in order else len(order))
    return {"runs": [*runs, this_run], "results": rows, "details": {**kept_details, **details}}


def main(argv: list[str] | None = None) -> int:
    """Run the chosen benchmarks; returns 1 if one of them failed, else 0."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="small sizes: a smoke run")
    parser.add_argument("--only", type=_names, help="comma-separated benchmarks to run")
    parser.add_argument(
        "--skip", type=_names, default=[], help="comma-separated benchmarks to skip"
    )
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT, help="JSON file (%(default)s)")
    parser.add_argument(
        "--pymc-python",
        default=str(DEFAULT_PYMC) if DEFAULT_PYMC.exists() else None,
        help="Python of the environment with PyMC (default: .venv-bench/bin/python if present)",
    )
    parser.add_argument("--no-pymc", action="store_true", help="skip the PyMC runs")
    parser.add_argument(
        "--markdown",
        type=Path,
        metavar="JSON",
        help="print the results of an earlier run as Markdown tables and exit (runs nothing)",
    )
    parser.add_argument(
        "--merge",
        action="store_true",
        help="replace only the benchmarks run now in an existing --out file, keep the others",
    )
    args = parser.parse_args(argv)
    if args.markdown:
        format_markdown(json.loads(args.markdown.read_text())["results"], sys.stdout)
        return 0

    names = [n for n in (args.only or BENCHMARKS) if n not in args.skip]
    # Short benchmark chains trip the package's sampler warnings; the JSON keeps diagnostics.
    warnings.filterwarnings("ignore", message="sampler trouble")
    warnings.filterwarnings("ignore", message="weights not identified")
    sizes = QUICK if args.quick else FULL
    pymc_python = None if args.no_pymc else args.pymc_python
    started = datetime.datetime.now(datetime.UTC)
    machine = describe_machine(pymc_python)
    print(
        f"# {machine['cpu']}, {machine['cores']} cores, {machine['memory_gib']} GiB; "
        f"JAX on {', '.join(machine['jax_devices'])}; load average {machine['load_average_start']}",
        file=sys.stderr,
    )
    results: list[Result] = []
    failed: list[str] = []
    done: list[str] = []
    previous = json.loads(args.out.read_text()) if args.merge and args.out.exists() else None
    with tempfile.TemporaryDirectory(prefix="bayes-modirl-bench-") as workdir:
        ctx = Context(sizes=sizes, workdir=Path(workdir), pymc_python=pymc_python)
        for name in names:
            print(f"# running {name} ...", file=sys.stderr, flush=True)
            try:
                rows = BENCHMARKS[name](ctx)
            except Exception as exc:  # report and go on with the other benchmarks
                traceback.print_exc()
                failed.append(name)
                rows = [Result(name, "FAILED", None, "", note=f"{type(exc).__name__}: {exc}"[:120])]
            results += rows
            format_table(rows, sys.stderr)
            done.append(name)
            machine["load_average_end"] = load_average()
            this_run = {
                "command": ["benchmarks/run.py", *(sys.argv[1:] if argv is None else argv)],
                "benchmarks": list(done),
                "quick": args.quick,
                "started": started.isoformat(timespec="seconds"),
                "finished": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
                "machine": machine,
                "sizes": dataclasses.asdict(sizes),
            }
            write_json(args.out, _combine(previous, this_run, results, ctx.details))
    format_table(results, sys.stdout)
    print(f"\nwrote {args.out}", file=sys.stderr)
    if failed:
        print(f"failed: {', '.join(failed)}", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
