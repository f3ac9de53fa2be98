"""Measuring tools: wall and CPU time, whole processes (wall time, peak memory), compilations.

The machine the figures in docs/performance.md come from is shared, so every timing records
the process's CPU time next to its wall time: a wall time well above the CPU time of a
single-threaded run means the process waited for a core.
"""

from __future__ import annotations

import os
import signal
import subprocess
import tempfile
import threading
import time
from collections import Counter
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

__all__ = ["CompileCounter", "ProcessResult", "Timing", "repeat", "run_process", "timer"]


@dataclass
class Timing:
    """Wall-clock and CPU seconds (of this process, all threads) of a timed block."""

    wall: float = float("nan")
    cpu: float = float("nan")


@contextmanager
def timer() -> Iterator[Timing]:
    """Time a block: ``with timer() as t: ...``, then ``t.wall`` and ``t.cpu``."""
    out = Timing()
    wall, cpu = time.perf_counter(), time.process_time()
    try:
        yield out
    finally:
        out.wall = time.perf_counter() - wall
        out.cpu = time.process_time() - cpu


def repeat(fn: Callable[[int], Any], n: int) -> tuple[list[Timing], list[Any]]:
    """Call ``fn(i)`` for ``i < n``; the timings and results of every call."""
    timings, results = [], []
    for i in range(n):
        with timer() as t:
            results.append(fn(i))
        timings.append(t)
    return timings, results


@dataclass(frozen=True)
class ProcessResult:
    """A finished child process.

    Attributes
    ----------
    wall : float
        Seconds from launch to exit (interpreter start and teardown included).
    cpu : float
        User + system CPU seconds of the child (and of children it waited for).
    max_rss_mib : float
        Peak resident memory of the child process, MiB (its own, not its children's).
    tree_rss_mib : float
        Peak of the summed resident memory of the child and its descendants (worker
        processes), MiB, sampled every 20 ms.
    returncode : int
    output : str
        Its stdout and stderr, interleaved.
    """

    wall: float
    cpu: float
    max_rss_mib: float
    tree_rss_mib: float
    returncode: int
    output: str


def run_process(
    cmd: Sequence[str],
    *,
    env: Mapping[str, str] | None = None,
    cwd: str | Path | None = None,
    timeout: float = 1800.0,
) -> ProcessResult:
    """Run a command to completion and measure its wall time, CPU time and peak memory.

    Peak memory is the child's ``VmHWM`` (high-water mark of its resident set since its
    ``exec``), read from ``/proc`` every 20 ms while it runs (the last reading is the peak
    up to 20 ms before exit), and the peak of the resident memory summed over the child
    and the processes it starts. (``wait4``'s ``ru_maxrss`` would not do: it includes the
    memory of the forked benchmark process before ``exec``.) Where ``/proc`` is missing,
    ``ru_maxrss`` is used. The child's output goes to a temporary file (no pipe can fill
    up); a child still running after ``timeout`` seconds is killed with its process group.

    Raises
    ------
    RuntimeError
        If the command fails or times out; the message ends with the tail of its output.
    """
    with tempfile.TemporaryFile(mode="w+") as log:
        start = time.perf_counter()
        proc = subprocess.Popen(
            list(cmd),
            stdout=log,
            stderr=subprocess.STDOUT,
            env=None if env is None else dict(env),
            cwd=cwd,
            start_new_session=True,
        )
        killer = threading.Timer(timeout, os.killpg, (proc.pid, signal.SIGKILL))
        killer.start()
        done = threading.Event()
        peak = [0.0, 0.0]
        watcher = threading.Thread(target=_watch_memory, args=(proc.pid, done, peak), daemon=True)
        watcher.start()
        try:
            _, status, usage = os.wait4(proc.pid, 0)
        finally:
            done.set()
            killer.cancel()
            watcher.join()
        wall = time.perf_counter() - start
        proc.returncode = os.waitstatus_to_exitcode(status)
        log.seek(0)
        output = log.read()
    if proc.returncode != 0:
        tail = "\n".join(output.splitlines()[-15:])
        raise RuntimeError(f"{' '.join(cmd)} exited with {proc.returncode}:\n{tail}")
    return ProcessResult(
        wall=wall,
        cpu=usage.ru_utime + usage.ru_stime,
        max_rss_mib=peak[0] or usage.ru_maxrss / 1024.0,  # KiB on Linux
        tree_rss_mib=max(peak[1], peak[0]),
        returncode=proc.returncode,
        output=output,
    )


def _status_kib(pid: int, field: str) -> int:
    """A ``/proc/<pid>/status`` field in KiB (0 if the process or the field is gone)."""
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith(field):
                return int(line.split()[1])
    except (OSError, ValueError):
        pass
    return 0


def _descendants(pid: int) -> list[int]:
    """``pid`` and every process below it (from ``/proc/<pid>/task/*/children``)."""
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        for children in Path(f"/proc/{p}/task").glob("*/children"):
            try:
                todo += [int(c) for c in children.read_text().split()]
            except (OSError, ValueError):
                pass
    return out


def _watch_memory(pid: int, done: threading.Event, peak: list[float]) -> None:
    """Until ``done``: ``peak[0]`` = largest ``VmHWM`` of ``pid`` and ``peak[1]`` = largest
    sum of ``VmRSS`` over ``pid`` and its descendants (worker processes), both in MiB."""
    while not done.is_set():
        peak[0] = max(peak[0], _status_kib(pid, "VmHWM:") / 1024.0)
        tree = sum(_status_kib(p, "VmRSS:") for p in _descendants(pid))
        peak[1] = max(peak[1], tree / 1024.0)
        done.wait(0.02)


class CompileCounter:
    """Count XLA compilations in a block, by the name of the compiled function.

    Listens to JAX's ``/jax/core/compile/backend_compile_duration`` monitoring event, which
    fires once per backend compilation (a hit in the persistent compilation cache counts
    too: it replaces a compilation).

    Examples
    --------
    >>> with CompileCounter() as compiles:
    ...     jax.jit(lambda x: x + 1)(1.0)
    >>> compiles.total
    1
    """

    EVENT = "/jax/core/compile/backend_compile_duration"

    def __init__(self) -> None:
        self.by_function: Counter[str] = Counter()
        self.seconds_by_function: Counter[str] = Counter()

    def _listen(self, event: str, duration: float, **kwargs: Any) -> None:
        if event == self.EVENT:
            name = str(kwargs.get("fun_name", "?"))
            self.by_function[name] += 1
            self.seconds_by_function[name] += duration

    @property
    def seconds(self) -> float:
        """Seconds spent compiling."""
        return sum(self.seconds_by_function.values())

    def heaviest(self) -> tuple[str, int]:
        """The function that took longest to compile (in total) and how often it compiled."""
        name = max(self.seconds_by_function, key=self.seconds_by_function.__getitem__)
        return name, self.by_function[name]

    @property
    def total(self) -> int:
        """Number of compilations seen."""
        return sum(self.by_function.values())

    def __enter__(self) -> CompileCounter:
        import jax.monitoring

        jax.monitoring.register_event_duration_secs_listener(self._listen)
        return self

    def __exit__(self, *exc: object) -> None:
        import jax.monitoring

        jax.monitoring.unregister_event_duration_listener(self._listen)
