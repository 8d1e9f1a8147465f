"""`antmorph study run`: execute a study's ready tasks, K at a time, until none is left.

Each of the K slots is a thread that claims a task (:mod:`antmorph.store.studies`), runs it and
records how it ended. Every task is idempotent by construction: a run or branch has a
deterministic name, so a task claimed again after its process died finds its run and resumes
it (the run loop's own guarantee makes the result identical to an uninterrupted run); an
evaluation adds only the episodes not stored yet; the report rewrites its files. So a SIGKILL at
any moment loses at most the generation or the chunk of episodes in flight.

The slots share the workers: on Ray, one executor whose actors queue the chunks of every run, so
while one run's master does its ES update and commit, the other runs' rollouts keep the actors
busy; on the process pool, each slot has its own workers and the kernel shares the cores.
Ctrl-C asks every slot to stop after its current generation (or chunk of episodes); a second
Ctrl-C stops at once (the runs then resume from their last commit, as after a kill).
"""

from __future__ import annotations

import contextlib
import importlib.util
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

from antmorph import interrupts
from antmorph.errors import ConfigError
from antmorph.evolution import loop
from antmorph.evolution.config import RunConfig
from antmorph.evolution.evaluation import EvaluationProtocol, evaluate_run
from antmorph.exec.base import Executor
from antmorph.exec.factory import EXECUTORS, make_executor
from antmorph.store import RunStatus, RunStore, UnknownRunError
from antmorph.store.studies import StudyInfo, StudyStore, TaskInfo
from antmorph.study.specs import (
    BranchTaskSpec,
    EvaluateTaskSpec,
    RunTaskSpec,
    task_spec,
    trained_names,
    training_spec,
)

POLL_S = 2.0
"""How often an idle slot looks for a task that another process's work has made ready."""

HEARTBEAT_S = 30.0
"""How often the tasks this process holds beat (a holder on another host is judged by it)."""


class StudyStopped(KeyboardInterrupt):
    """Raised inside a slot's task at its next commit once the study was asked to stop; the run
    loop treats it as Ctrl-C (INTERRUPTED, resumable)."""


@dataclass
class Events:
    """What the runner tells the progress display, from any slot (calls are serialised)."""

    started: Callable[[TaskInfo], None] = lambda task: None
    finished: Callable[[TaskInfo, float], None] = lambda task, seconds: None
    failed: Callable[[TaskInfo, str], None] = lambda task, message: None
    generation: Callable[[TaskInfo, object], None] = lambda task, report: None
    episodes: Callable[[TaskInfo, int, int], None] = lambda task, done, total: None
    warn: Callable[[str], None] = lambda message: None
    lock: threading.Lock = field(default_factory=threading.Lock)

    def __call__(self, name: str, *args) -> None:
        with self.lock:
            getattr(self, name)(*args)


@dataclass
class Tally:
    """What one `study run` did: tasks done, tasks failed, whether it was interrupted."""

    done: int = 0
    failed: list[str] = field(default_factory=list)
    interrupted: bool = False


class StudyRunner:
    """Runs one study's tasks in ``concurrent`` slots; ``executor_for(slot)`` gives each slot's
    executor (the same object for every slot when it is shared)."""

    def __init__(
        self,
        target,
        name: str,
        executor_for,
        *,
        concurrent: int = 1,
        events: Events | None = None,
        poll_s: float = POLL_S,
    ) -> None:
        self.target, self.name, self.executor_for = target, name, executor_for
        self.concurrent, self.events, self.poll_s = concurrent, events or Events(), poll_s
        self.stop = threading.Event()
        self.outcome = Tally()
        self._held: dict[int, TaskInfo] = {}
        self._lock = threading.Lock()

    def run(self) -> Tally:
        with StudyStore(self.target) as studies:
            study = studies.get(self.name)
        ended = [threading.Event() for _ in range(self.concurrent)]
        slots = [
            threading.Thread(
                target=self._slot, args=(i, study, ended[i]), daemon=True, name=f"study-slot-{i}"
            )
            for i in range(self.concurrent)
        ]
        beaten = threading.Event()
        beat = threading.Thread(
            target=self._beat, args=(beaten,), daemon=True, name="study-heartbeat"
        )
        for thread in (*slots, beat):
            thread.start()
        try:
            _wait_for(ended)
        except KeyboardInterrupt:
            self.outcome.interrupted = True
            self.stop.set()
            self.events(
                "warn",
                "stopping: every task stops after its current generation or "
                "chunk of episodes (Ctrl-C again to stop now)",
            )
            _wait_for(ended)
        self.stop.set()
        # the heartbeat's store closed before returning: a caller that reads the file next
        # (Client.run_study, then anything) never has a thread of this one still holding it,
        # its last beat or its close (which folds the log into the file) landing later
        _wait_for([beaten])
        return self.outcome

    # -- one slot --------------------------------------------------------------------------------

    def _slot(self, slot: int, study: StudyInfo, ended: threading.Event) -> None:
        try:
            with StudyStore(self.target) as studies, RunStore(self.target, create=False) as store:
                while not self.stop.is_set():
                    task = studies.claim(study.id)
                    if task is None:
                        if self._finished(studies):
                            return
                        self.stop.wait(self.poll_s)
                        continue
                    self._hold(task)
                    self._execute(slot, task, studies, store, study)
                    self._hold(task, release=True)
        finally:
            ended.set()

    def _finished(self, studies: StudyStore) -> bool:
        """Nothing left this process could ever claim: every task DONE, FAILED or waiting on a
        FAILED one. Tasks running in other processes (or whose merge is to come) mean wait."""
        info = studies.get(self.name)
        blocked = _blocked(info)
        return all(t.state == "DONE" or t.key in blocked for t in info.tasks)

    def _execute(self, slot, task: TaskInfo, studies: StudyStore, store: RunStore, study) -> None:
        started = time.perf_counter()
        self.events("started", task)
        try:
            execute(task, store, self.executor_for(slot), study, self.events, self.stop)
        except (KeyboardInterrupt, loop.RunInterruptedError):
            studies.release(task)
            return
        except Exception as error:
            message = f"{type(error).__name__}: {error}".splitlines()[0]
            studies.fail(task, message + "\n" + traceback.format_exc())
            with self._lock:
                self.outcome.failed.append(f"{task.key}: {message}")
            self.events("failed", task, message)
            return
        studies.finish(task)
        with self._lock:
            self.outcome.done += 1
        self.events("finished", task, time.perf_counter() - started)

    def _hold(self, task: TaskInfo, *, release: bool = False) -> None:
        with self._lock:
            if release:
                self._held.pop(task.id, None)
            else:
                self._held[task.id] = task

    def _beat(self, ended: threading.Event) -> None:
        try:
            with StudyStore(self.target) as studies:
                while not self.stop.wait(HEARTBEAT_S):
                    with self._lock:
                        held = list(self._held.values())
                    with contextlib.suppress(Exception):  # a missed beat is retried; never fatal
                        studies.heartbeat(held)
        finally:
            ended.set()


def _wait_for(ended: list[threading.Event]) -> None:
    """Until every slot has ended. Waiting on Events and not ``Thread.join``: a Ctrl-C that
    lands inside ``join(timeout)`` can leave CPython (3.11) taking a still-running thread for
    ended, and the interpreter then shuts down under a slot that is inside MuJoCo (a crash at
    exit, or a run left RUNNING instead of INTERRUPTED). Each turn is a safe point: a Ctrl-C or
    SIGTERM a finalizer swallowed in this (the main) thread is raised here, where the study stops
    as after any Ctrl-C (``antmorph.interrupts``)."""
    for event in ended:
        while not event.wait(0.5):
            interrupts.safe_point()


def _blocked(info: StudyInfo) -> set[str]:
    """Keys of tasks that can never run: FAILED, or depending (at any depth) on a FAILED one."""
    by_key = {t.key: t for t in info.tasks}
    blocked = {t.key for t in info.tasks if t.state == "FAILED"}
    changed = True
    while changed:
        changed = False
        for task in info.tasks:
            if task.key not in blocked and any(d in blocked for d in task.depends):
                blocked.add(task.key)
                changed = True
    return blocked | {k for k in by_key if k in blocked}


# -- what each kind of task does ----------------------------------------------------------------


def execute(
    task: TaskInfo,
    store: RunStore,
    executor,
    study: StudyInfo,
    events: Events,
    stop: threading.Event,
) -> None:
    """Do the task, or what is left of it (it may have been started by a process now dead)."""

    def listener(report) -> None:
        events("generation", task, report)
        if stop.is_set():
            raise StudyStopped

    def progress(done: int, total: int) -> None:
        events("episodes", task, done, total)
        if stop.is_set() and done < total:
            raise StudyStopped

    spec = task_spec(task)  # ValueError: a kind or spec this version does not know
    if isinstance(spec, RunTaskSpec):
        _run(spec, store, executor, listener)
    elif isinstance(spec, BranchTaskSpec):
        _branch(spec, store, executor, study, listener)
    elif isinstance(spec, EvaluateTaskSpec):
        protocol = EvaluationProtocol.from_definition(
            study.settings["protocol"], study.settings["protocol_definition"]
        )
        result = evaluate_run(store, spec.run, executor, protocol, progress=progress)
        if not result.complete:
            raise RuntimeError(f"evaluation of {spec.run} is incomplete")
    else:
        out = spec.out or study.settings.get("report_dir")
        write_report(
            store, study, out, figures=spec.figures, warn=lambda message: events("warn", message)
        )


def _existing(store: RunStore, name: str):
    try:
        return store.get_run(name)
    except UnknownRunError:
        return None


def _run(spec: RunTaskSpec, store: RunStore, executor, listener) -> None:
    run = _existing(store, spec.name)
    if run is None:
        config = RunConfig.from_dict(spec.config)
        loop.start(
            store,
            config,
            spec.seed,
            executor,
            name=spec.name,
            preset=spec.preset,
            listener=listener,
        )
    elif run.status is not RunStatus.FINISHED:
        _check_config(run, spec)
        loop.resume(store, run.id, executor, listener=listener)


def _branch(spec: BranchTaskSpec, store: RunStore, executor, study: StudyInfo, listener) -> None:
    run = _existing(store, spec.name)
    if run is not None:
        if run.status is not RunStatus.FINISHED:
            _check_config(run, spec)
            loop.resume(store, run.id, executor, listener=listener)
        return
    parent_spec = next(training_spec(t) for t in study.tasks if t.key == spec.parent)
    parent = store.get_run(parent_spec.name)
    merge = next(
        (m for m in store.merge_events(parent.id) if m.generation == spec.merge_generation - 1),
        None,
    )
    if merge is None:
        raise RuntimeError(
            f"run {parent.name} has no merge after generation {spec.merge_generation - 1}"
        )
    config = RunConfig.from_dict(spec.config)
    loop.branch(
        store,
        merge.id,
        executor,
        generations=config.generations,
        merge_at=(),
        name=spec.name,
        listener=listener,
    )


def _check_config(run, spec: RunTaskSpec | BranchTaskSpec) -> None:
    """A run found under a task's name must be the task's run, not one made by hand."""
    if RunConfig.from_dict(run.config) != RunConfig.from_dict(spec.config):
        raise ConfigError(
            f"run {run.name!r} exists with another config than the study plans; "
            "rename or remove it (antmorph rename / rm)"
        )


def study_runs(study: StudyInfo) -> list[str]:
    """The run names of a study's runs and branches, in plan order."""
    return trained_names(study.tasks)


def _started_runs(store: RunStore, study: StudyInfo) -> list[str]:
    """The study's runs that exist: a report before the end shows what is there."""
    from antmorph.store import UnknownRunError

    started = []
    for name in study_runs(study):
        try:
            store.get_run(name)
        except UnknownRunError:
            continue
        started.append(name)
    return started


def write_report(
    store: RunStore,
    study: StudyInfo,
    out: str | None,
    *,
    figures: bool = True,
    warn: Callable[[str], None] | None = None,
) -> Path:
    """Table 1 (text and JSON) and the `report --plots` figures of the study's runs into
    ``out`` (default ``./<study>-report``), from the open ``store`` (:mod:`antmorph.report`).
    ``warn``: told why the figures lack filmstrips (no OpenGL back end)."""
    from antmorph.report import build_report
    from antmorph.report import write_report as write_files
    from antmorph.report.primary import from_json as primaries_from_json

    started = _started_runs(store, study)
    if not started:  # a report of no runs has no table to show
        raise ConfigError(
            f"no run of study {study.name!r} has started yet: nothing to report "
            "(study show lists its tasks)"
        )
    directory = Path(out or f"{study.name}-report")
    with store.reading():
        runs = [store.get_run(name) for name in started]
        # Its hints name the database by the store's URL, as when this task ran the
        # `antmorph report` command with --db URL: table1.txt is read later, elsewhere.
        database = store.url.render_as_string(hide_password=False)
        primary = primaries_from_json(study.settings.get("primary"))
        report = build_report(
            store,
            runs,
            study.settings["protocol"],
            database=database,
            primary=primary,
            grid=study.settings.get("grid"),
        )
        return write_files(report, directory, figures=figures, warn=warn)


class SlotExecutors:
    """The executors of a study's slots, made on first use: one per slot on the pool and serial
    executors (each slot its own ``workers`` processes), one shared by every slot on Ray (its
    actors queue every run's chunks). Closed together; a callable for :class:`StudyRunner`."""

    def __init__(
        self,
        kind: str,
        workers: int | None,
        address: str | None,
        warn: Callable[[str], None],
        *,
        option: str = "--workers",
    ) -> None:
        if kind not in EXECUTORS:  # here, not in a slot, where it would fail a task
            raise ConfigError(f"unknown executor {kind!r}; choose from {', '.join(EXECUTORS)}")
        if kind == "ray" and importlib.util.find_spec("ray") is None:
            raise ConfigError("the ray executor needs Ray: pip install 'antmorph[ray]'")
        self.kind, self.workers, self.address, self.warn = kind, workers, address, warn
        self.option = option
        self.made: dict[int, Executor] = {}
        self._lock = threading.Lock()

    def __enter__(self) -> SlotExecutors:
        return self

    def __call__(self, slot: int):
        key = 0 if self.kind == "ray" else slot
        with self._lock:
            if key not in self.made:
                self.made[key] = make_executor(
                    self.kind, self.workers, self.address, warn=self.warn, option=self.option
                )
            return self.made[key]

    def __exit__(self, *exc) -> None:
        for executor in self.made.values():
            executor.close()
