"""The executor contract: map a problem over small items, results in item order.

A :class:`Problem` is the heavy, slowly changing part (a body, a network layout, a rule
assignment: constant between merges). A worker builds it once and keeps the built function under
``problem.key``. The payload is what changes every call (the ES mean, σ, generation, seed); it is
shipped at most once per chunk of items, never per item (the pool sends it once per worker and
call, Ray puts it in the object store once per call). Items are small (candidate indices).

Results are deterministic by item, so work lost with a dead worker is simply run again.
"""

from __future__ import annotations

import os
import signal
import threading
from collections import OrderedDict
from collections.abc import Callable, Iterator, Sequence
from typing import Any, Protocol, TypeVar

from antmorph.errors import AntmorphError

BuiltProblem = Callable[[Any, Any], Any]  # fn(payload, item) -> result
MAX_DEATHS = 3  # worker deaths tolerated in one map call before it fails
_CACHE_SIZE = 4  # built problems kept per worker (training, evaluation, a merge's old and new)
_local = threading.local()  # each thread's built problems: a built Episode is not thread-safe


def built_problems() -> OrderedDict[str, BuiltProblem]:
    """The problems this thread has built, by key. Worker processes have one thread; in the
    master, ``--executor serial`` with concurrent runs maps from several threads, and two runs
    whose problems have one key (same network, body and length) must not share one Episode."""
    if not hasattr(_local, "built"):
        _local.built = OrderedDict()
    return _local.built


class Problem(Protocol):
    """Picklable description of a problem; two problems with the same key build the same thing."""

    @property
    def key(self) -> str: ...

    def build(self) -> BuiltProblem: ...


class Executor(Protocol):
    """Runs problems; subclasses implement ``map`` and ``close`` and inherit the context manager."""

    def map(self, problem: Problem, payload: Any, items: Sequence[Any]) -> list[Any]:
        """``[problem.build()(payload, item) for item in items]``, wherever it runs."""
        ...

    def close(self) -> None:
        """Release the workers; idempotent."""
        ...

    def __enter__(self: E) -> E:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


E = TypeVar("E", bound=Executor)


class WorkerDeathError(AntmorphError, RuntimeError):
    """Workers kept dying (killed, segfault, out of memory) while running a problem."""


def run_chunk(problem: Problem, payload: Any, items: Sequence) -> list:
    """What a worker does with one chunk: build the problem unless this process has it, apply."""
    built = built_problems()
    if problem.key in built:
        built.move_to_end(problem.key)
    else:
        built[problem.key] = problem.build()
        while len(built) > _CACHE_SIZE:
            built.popitem(last=False)
    fn = built[problem.key]
    return [fn(payload, item) for item in items]


def guided_chunks(n_items: int, n_workers: int) -> Iterator[range]:
    """Item ranges that shrink as work runs out (OpenMP's guided schedule): few tasks, and the
    last ones small, so no worker idles long at the end of a generation."""
    start = 0
    while start < n_items:
        size = max(1, (n_items - start) // (2 * n_workers))
        yield range(start, min(n_items, start + size))
        start += size


def pin_blas_threads() -> None:
    """One BLAS/OpenMP thread in this process: workers share the cores, and BLAS results may
    depend on the thread count. Env vars reach libraries loaded later, threadpoolctl loaded ones."""
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS", "BLIS_NUM_THREADS"):
        os.environ[var] = "1"
    from threadpoolctl import threadpool_limits

    threadpool_limits(limits=1)


def available_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def describe_death(exitcode: int | None) -> str:
    """'killed by SIGKILL' rather than 'exit code -9'."""
    if exitcode is not None and exitcode < 0:
        try:
            return f"killed by {signal.Signals(-exitcode).name}"
        except ValueError:
            pass
    return f"exit code {exitcode}"
