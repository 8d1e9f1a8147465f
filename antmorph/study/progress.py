"""How far a study is, and when it will be done: what `study run` shows (:mod:`antmorph.cli.study`
only displays it).

Tasks differ a thousandfold in cost, so the ETA weighs each by its planned env steps: the work
done is the planned steps of the finished tasks plus each running task's fraction (generations
or episodes) of its own. Its rate is this process's, exponentially weighted (:class:`WorkRate`).
"""

from __future__ import annotations

import math
from collections.abc import Iterable

ETA_WINDOW_S = 600.0
"""Time constant of the rate behind `study run`'s ETA (:class:`WorkRate`)."""

STEPS_WINDOW_S = 60.0
"""steps/s is measured over the generations of this many last seconds."""


class WorkRate:
    """Planned steps credited per second, exponentially weighted with time constant
    ETA_WINDOW_S: each credit adds its work and the seconds since the last one, and everything
    before it fades by exp(−seconds / ETA_WINDOW_S). Recent work counts most, so a slow stretch
    (a merge's K-Means, numba's first compile, a wait for another process's task) fades within
    minutes; the average since the start kept it for the whole study. While less than a window
    has passed it is that average."""

    def __init__(self, began: float, window_s: float = ETA_WINDOW_S) -> None:
        self.work, self.seconds, self.last, self.window_s = 0.0, 0.0, began, window_s

    def credit(self, work: float, now: float) -> None:
        fade = math.exp(-(now - self.last) / self.window_s)
        self.work = self.work * fade + work
        self.seconds = self.seconds * fade + (now - self.last)
        self.last = now

    @property
    def per_s(self) -> float | None:
        return self.work / self.seconds if self.work > 0 and self.seconds > 0 else None


class StudyProgress:
    """The planned work of a study's tasks (``tasks``: TaskInfo-like, with ``key``,
    ``cost_steps`` and ``state``) done so far, the rate this process does it at, and the
    seconds left at that rate. ``now``: the clock's reading at the start."""

    def __init__(self, tasks: Iterable, now: float, window_s: float = ETA_WINDOW_S) -> None:
        tasks = list(tasks)
        self.cost = {t.key: t.cost_steps for t in tasks}
        self.total = sum(self.cost.values())
        self.work = sum(t.cost_steps for t in tasks if t.state == "DONE")
        self.fraction: dict[str, float] = {}
        self.rate = WorkRate(now, window_s)
        self._steps: list[tuple[float, int]] = []

    def advance(self, key: str, fraction: float, first_step: float, now: float) -> None:
        """Task ``key`` has reached ``fraction`` of its work (``first_step``: one unit's share,
        what a task first seen here is taken to have done since it started)."""
        before = self.fraction.get(key, max(0.0, fraction - first_step))
        self.fraction[key] = fraction
        if fraction > before:
            self.rate.credit(self.cost[key] * (fraction - before), now)

    def generation(
        self,
        key: str,
        merge_generation: int,
        generation: int,
        total: int,
        env_steps: int,
        now: float,
    ) -> None:
        """A run or branch (from ``merge_generation``; a run: 0) ended ``generation`` of
        ``total`` after ``env_steps`` env steps."""
        length = max(1, total - merge_generation)
        self.advance(key, (generation + 1 - merge_generation) / length, 1 / length, now)
        self._steps = [(t, s) for t, s in self._steps if now - t < STEPS_WINDOW_S]
        self._steps.append((now, env_steps))

    def episodes(self, key: str, done: int, total: int, now: float) -> None:
        """An evaluation has ``done`` of its ``total`` episodes."""
        self.advance(key, done / max(1, total), 1 / max(1, total), now)

    def finished(self, key: str, now: float) -> None:
        self.advance(key, 1.0, 1.0, now)
        self.fraction.pop(key, None)
        self.work += self.cost[key]

    def stopped(self, key: str) -> None:
        """The task ended here without finishing (it failed): its part done counts no more."""
        self.fraction.pop(key, None)

    @property
    def steps_per_s(self) -> float | None:
        """Env steps per second over the last STEPS_WINDOW_S (None: fewer than two
        generations there)."""
        window = self._steps
        if len(window) > 1 and window[-1][0] > window[0][0]:
            return sum(s for _, s in window[1:]) / (window[-1][0] - window[0][0])
        return None

    @property
    def remaining_s(self) -> float | None:
        """Seconds left at this process's rate (None: no work done here yet)."""
        work = self.work + sum(self.cost[k] * f for k, f in self.fraction.items())
        return None if self.rate.per_s is None else (self.total - work) / self.rate.per_s
