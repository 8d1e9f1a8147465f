"""Executors: run a problem over items, serially, on worker processes or on Ray.

All of them give identical results for the same problem, payload and items; see
:mod:`antmorph.exec.base` for the contract and :mod:`antmorph.exec.generation` for one ES
generation on top of it. The Ray executor lives in :mod:`antmorph.exec.ray_executor` (Ray is an
optional dependency, imported only there).
"""

from antmorph.exec.base import Executor, Problem, WorkerDeathError
from antmorph.exec.generation import GenerationProblem, evaluate_generation, run_generation
from antmorph.exec.pool import PoolExecutor
from antmorph.exec.serial import SerialExecutor

__all__ = [
    "Executor",
    "GenerationProblem",
    "PoolExecutor",
    "Problem",
    "SerialExecutor",
    "WorkerDeathError",
    "evaluate_generation",
    "run_generation",
]
