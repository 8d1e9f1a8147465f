"""Small problems for tests and benchmarks, importable by every worker (pool or Ray)."""

from __future__ import annotations

import os
import signal
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from antmorph.exec.base import BuiltProblem, Problem

_builds: dict[str, int] = {}  # times this process built each problem


class ToyOutcome(NamedTuple):
    fitness: float
    steps: int


@dataclass(frozen=True)
class NoisyQuadratic:
    """An evaluator problem: fitness −‖θ − ½‖² plus seeded noise, after ``steps`` rounds of work
    the size of a 28→128→64→8 network step (so benchmarks have something to parallelise)."""

    dim: int
    steps: int = 0
    noise: float = 0.01

    @property
    def key(self) -> str:
        return f"noisy-quadratic-{self.dim}-{self.steps}-{self.noise}"

    def build(self):
        layers = [np.full((n_in, n_out), 0.01) for n_in, n_out in ((28, 128), (128, 64), (64, 8))]

        def evaluate(params: np.ndarray, seed: int) -> ToyOutcome:
            rng = np.random.default_rng(seed)
            activity = rng.standard_normal(28)
            for _ in range(self.steps):
                x = activity
                for weights in layers:
                    x = np.tanh(x @ weights)
            fitness = -float(np.sum((params[: self.dim] - 0.5) ** 2))
            return ToyOutcome(fitness + self.noise * rng.standard_normal(), self.steps)

        return evaluate


@dataclass(frozen=True)
class KillsWorker:
    """Wraps a problem; at ``item`` it SIGKILLs its own process: once if ``marker`` names a file
    that does not exist yet (it creates it), every time if ``marker`` is None."""

    problem: Problem
    item: Any
    marker: str | None = None

    @property
    def key(self) -> str:
        return f"kills-worker[{self.problem.key}, {self.item!r}, {self.marker}]"

    def build(self) -> BuiltProblem:
        fn = self.problem.build()

        def run(payload: Any, item: Any) -> Any:
            if item == self.item and (self.marker is None or _create(self.marker)):
                os.kill(os.getpid(), signal.SIGKILL)
            return fn(payload, item)

        return run


@dataclass(frozen=True)
class Echo:
    """Each item back, the payload unused: what an executor costs by itself."""

    key: str = "echo"

    def build(self) -> BuiltProblem:
        return lambda payload, item: item


@dataclass(frozen=True)
class RaisesAt:
    """Raises ``ValueError`` at ``item``: a bug in a problem, which must surface, not be retried."""

    item: Any

    @property
    def key(self) -> str:
        return f"raises-at[{self.item!r}]"

    def build(self) -> BuiltProblem:
        def run(payload: Any, item: Any) -> Any:
            if item == self.item:
                raise ValueError(f"bad item {item}")
            return item

        return run


@dataclass(frozen=True)
class BlasThreads:
    """Each item → the largest thread count of any BLAS/OpenMP pool in the worker."""

    key: str = "blas-threads"

    def build(self) -> BuiltProblem:
        from threadpoolctl import threadpool_info

        return lambda payload, item: max((p["num_threads"] for p in threadpool_info()), default=1)


@dataclass(frozen=True)
class WorkerIdentity:
    """Each item → (process id, times this process has built this problem)."""

    key: str = "worker-identity"

    def build(self) -> BuiltProblem:
        _builds[self.key] = builds = _builds.get(self.key, 0) + 1
        return lambda payload, item: (os.getpid(), builds)


def _create(path: str) -> bool:
    """Create ``path``; False if it already existed (atomic across processes)."""
    try:
        os.close(os.open(path, os.O_CREAT | os.O_EXCL))
    except FileExistsError:
        return False
    return True
