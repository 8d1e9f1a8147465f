"""The same worker code on Ray: a local Ray instance by default, or a cluster at ``address``.

One actor per CPU, each caching its built problems like a pool worker. A problem goes into the
object store once per call and an actor fetches it only for a key it lacks; the payload goes in
once per call and actors read it from shared memory. An actor that dies (killed, segfault, its
node lost) is replaced and its chunk re-run. On a cluster every node needs the same antmorph and
dependency versions installed (``ray start --head`` on one node, ``ray start --address=…`` on the
others, then ``RayExecutor(address=…)``).
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Sequence
from typing import Any

from antmorph.exec.base import (
    MAX_DEATHS,
    Executor,
    Problem,
    WorkerDeathError,
    available_cores,
    guided_chunks,
    pin_blas_threads,
    run_chunk,
)


class _Worker:
    """The body of a Ray actor."""

    def __init__(self) -> None:
        pin_blas_threads()
        self._problems: dict[str, Problem] = {}

    def run(self, key: str, problem_box: list, payload: Any, items: list) -> list:
        """``problem_box`` holds the problem's object ref; boxed, Ray does not fetch it for us."""
        if key not in self._problems:
            import ray

            self._problems[key] = ray.get(problem_box[0])
        return run_chunk(self._problems[key], payload, items)


class RayExecutor(Executor):
    def __init__(
        self,
        workers: int | None = None,
        *,
        address: str | None = None,
        max_deaths: int = MAX_DEATHS,
    ) -> None:
        """Start a local Ray with ``workers`` CPUs (default: all cores), or join ``address``
        (``"auto"``, ``"ray://host:10001"``, ...) and use as many actors as its CPUs."""
        import ray

        self._owns_ray = not ray.is_initialized()
        if self._owns_ray:
            local: dict[str, Any] = {
                "num_cpus": workers or available_cores(),
                "include_dashboard": False,
            }
            ray.init(
                address=address,
                logging_level=logging.WARNING,
                log_to_driver=False,
                **(local if address is None else {}),
            )
        self.workers = workers or int(ray.cluster_resources().get("CPU", 1))
        self.max_deaths = max_deaths
        # Any: Ray's types do not follow a class through ray.remote to its actors' .remote calls
        self._actor_class: Any = ray.remote(num_cpus=1, max_restarts=0)(_Worker)
        self._actors: list[Any] = [self._actor_class.remote() for _ in range(self.workers)]

    def map(self, problem: Problem, payload: Any, items: Sequence[Any]) -> list[Any]:
        import ray

        items = list(items)
        problem_box, payload_ref = [ray.put(problem)], ray.put(payload)
        pending = deque(guided_chunks(len(items), self.workers))
        idle = deque(range(self.workers))  # actor slots
        busy: dict[ray.ObjectRef, tuple[int, range]] = {}
        results: list[Any] = [None] * len(items)
        deaths: list[str] = []
        while pending or busy:
            while pending and idle:
                slot, chunk = idle.popleft(), pending.popleft()
                chunk_items = [items[i] for i in chunk]
                ref = self._actors[slot].run.remote(
                    problem.key, problem_box, payload_ref, chunk_items
                )
                busy[ref] = slot, chunk
            [ref], _ = ray.wait(list(busy), num_returns=1)
            slot, chunk = busy.pop(ref)
            try:
                results[chunk.start : chunk.stop] = ray.get(ref)
            except ray.exceptions.RayActorError as error:
                deaths.append(f"actor {slot}: {type(error).__name__}")
                if len(deaths) >= self.max_deaths:
                    self._replace(busy)  # leave no task of this call running
                    raise WorkerDeathError(
                        f"{len(deaths)} Ray actors died running problem {problem.key!r} "
                        f"({'; '.join(deaths)}); items {chunk.start}..{chunk.stop - 1} were in "
                        f"the last one"
                    ) from error
                self._actors[slot] = self._actor_class.remote()
                pending.appendleft(chunk)
            except BaseException:
                self._replace(busy)
                raise
            idle.append(slot)
        return results

    def close(self) -> None:
        import ray

        for actor in self._actors:
            ray.kill(actor)
        self._actors = []
        if self._owns_ray and ray.is_initialized():
            ray.shutdown()
        self._owns_ray = False

    def _replace(self, busy: dict) -> None:
        """Kill the actors still running tasks of an abandoned call, and start fresh ones."""
        import ray

        for slot, _ in busy.values():
            ray.kill(self._actors[slot])
            self._actors[slot] = self._actor_class.remote()
