"""Everything in this process: the reference the parallel executors must match exactly."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from antmorph.exec.base import Executor, Problem, run_chunk


class SerialExecutor(Executor):
    def map(self, problem: Problem, payload: Any, items: Sequence[Any]) -> list[Any]:
        return run_chunk(problem, payload, items)

    def close(self) -> None:
        pass
