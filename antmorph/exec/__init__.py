"""Executors: run a problem over items, serially, on worker processes or on Ray.

All of them give identical results for the same problem, payload and items; see
:mod:`antmorph.exec.base` for the contract; one ES generation on top of it is
:mod:`antmorph.evolution.generation`. The Ray executor lives in
:mod:`antmorph.exec.ray_executor` (Ray is an optional dependency, imported only there).
"""

from antmorph.exec.base import Executor, Problem, WorkerDeathError
from antmorph.exec.pool import PoolExecutor
from antmorph.exec.serial import SerialExecutor

__all__ = [
    "Executor",
    "PoolExecutor",
    "Problem",
    "SerialExecutor",
    "WorkerDeathError",
]
