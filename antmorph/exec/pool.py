"""Worker processes on this machine, one per core: the default executor.

Workers start with ``forkserver`` (``spawn`` where that is missing), never ``fork``: the master
may hold a database engine, and forked connections corrupt it. Each worker has its own pipe, so
the master knows which problems and which payload a worker already holds and ships each once
(a problem once per worker, a payload once per worker and call), and it sees a worker die at
once (its process sentinel): the chunk it held goes to a fresh worker. Chunks are re-run whole,
which is safe because results are deterministic by item.

Workers die with their master: on Linux the kernel signals them when their parent (the
forkserver, which itself exits when the master does) dies (``PR_SET_PDEATHSIG``), asked for right
after the fork, before the worker imports anything (:mod:`antmorph.exec.lifeline`, preloaded by the
forkserver); elsewhere a thread watches the parent pid. A worker whose master has gone exits
quietly, mid-chunk, instead of finishing the chunk and printing a ``BrokenPipeError`` traceback.
The forkserver starts with SIGINT ignored, and every process it forks restores that before it
runs anything: Ctrl-C in a terminal reaches the whole process group, and it is the master's to
handle (it stops the workers), never a ``KeyboardInterrupt`` traceback from a worker that is
still starting.

As with any ``spawn``/``forkserver`` pool, a script that uses it needs the
``if __name__ == "__main__":`` guard: workers import the main module. A main module with no file
to import (a script fed through stdin, ``python - <<EOF``; the prompt) is not imported: the
workers serve antmorph's problems, which never need it (:func:`_main_unneeded`).
"""

from __future__ import annotations

import contextlib
import multiprocessing as mp
import os
import pickle
import signal
import sys
import threading
import time
import traceback
from collections import deque
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from multiprocessing.connection import Connection, wait
from typing import Any

from antmorph.exec.base import (
    MAX_DEATHS,
    Executor,
    Problem,
    WorkerDeathError,
    available_cores,
    describe_death,
    guided_chunks,
    pin_blas_threads,
    run_chunk,
)
from antmorph.exec.lifeline import request_parent_death_signal
from antmorph.processes import pid_exists

LIFELINE = "antmorph.exec.lifeline"
"""The module the forkserver preloads so that its children die with it from their first step."""


class WorkerError(Exception):
    """Chained under an exception raised in a worker; its message is the worker's traceback."""


class PoolExecutor(Executor):
    def __init__(self, workers: int | None = None, *, max_deaths: int = MAX_DEATHS) -> None:
        self.workers = workers or available_cores()
        self.max_deaths = max_deaths
        method = "forkserver" if "forkserver" in mp.get_all_start_methods() else "spawn"
        self._context = mp.get_context(method)
        self._idle: list[_Worker] = []
        self._calls = 0
        self._forkserver_checked = False
        self._ensure_forkserver()  # now, before any progress line: see _start_forkserver

    def map(self, problem: Problem, payload: Any, items: Sequence[Any]) -> list[Any]:
        items = list(items)
        self._calls += 1
        message = _Message(problem.key, pickle.dumps(problem), self._calls, pickle.dumps(payload))
        pending = deque(guided_chunks(len(items), self.workers))
        busy: dict[Connection, tuple[_Worker, range]] = {}
        results: list[Any] = [None] * len(items)
        deaths: list[str] = []
        try:
            while pending or busy:
                while pending and len(busy) < self.workers:
                    worker, chunk = self._worker(), pending.popleft()
                    worker.send(message, [items[i] for i in chunk])
                    busy[worker.conn] = worker, chunk
                sentinels = {w.process.sentinel: w.conn for w, _ in busy.values()}
                for ready in wait([*busy, *sentinels]):
                    conn = sentinels.get(ready, ready) if isinstance(ready, int) else ready
                    if conn not in busy:
                        continue  # its reply and its sentinel were both ready
                    worker, chunk = busy.pop(conn)
                    reply = worker.receive()
                    if reply is None:
                        deaths.append(f"worker {worker.process.pid} {worker.death()}")
                        worker.stop()
                        if len(deaths) >= self.max_deaths:
                            raise WorkerDeathError(
                                f"{len(deaths)} worker processes died running problem "
                                f"{problem.key!r} ({'; '.join(deaths)}); items "
                                f"{chunk.start}..{chunk.stop - 1} were in the last one"
                            )
                        pending.appendleft(chunk)
                        continue
                    self._idle.append(worker)
                    results[chunk.start : chunk.stop] = reply.unwrap()
        finally:
            for worker, _ in busy.values():  # never let a stale reply reach the next call
                worker.stop()
        return results

    def close(self) -> None:
        while self._idle:
            self._idle.pop().stop()

    def _worker(self) -> _Worker:
        if self._idle:
            return self._idle.pop()
        self._ensure_forkserver()
        return _Worker.start(self._context)

    def _ensure_forkserver(self) -> None:
        if not self._forkserver_checked and self._context.get_start_method() == "forkserver":
            _start_forkserver(self._context)
            self._forkserver_checked = True


MASTERS_SIGNALS = (signal.SIGINT, signal.SIGTERM)
"""Ctrl-C, and SIGTERM, which the command line takes for Ctrl-C: the master's to handle (it stops
the workers after the chunk in hand), whether they reach it alone or its whole process group (a
terminal's Ctrl-C, ``systemctl stop``, a scheduler ending a job). The forkserver and its workers
ignore both."""


def _start_forkserver(context: mp.context.BaseContext) -> None:
    """This process's forkserver, unless it runs already: with :mod:`antmorph.exec.lifeline`
    preloaded, and started with SIGINT and SIGTERM ignored (:data:`MASTERS_SIGNALS`).

    An ignored signal stays ignored through fork and exec, and Python, finding SIGINT ignored at
    start-up, installs no ``KeyboardInterrupt`` handler; the forkserver records that disposition
    and every child it forks restores it first thing, before it unpickles or imports anything.
    Blocking SIGINT instead (as multiprocessing starts its resource tracker) does not reach the
    forkserver: the child of ``_posixsubprocess.fork_exec`` unblocks every signal (SigBlk 0 in
    its /proc status), and a worker still importing raised ``KeyboardInterrupt`` under a Ctrl-C
    (seen in one of five full test runs under load). The master blocks the two signals while
    they are ignored: Linux keeps a blocked signal pending even when its action is to ignore it,
    so a Ctrl-C during the spawn (5-20 ms here under load: 16 ms for the forkserver) reaches
    the master's own handler once it is back, instead of being lost and the command going on
    to the end. multiprocessing's resource tracker is started before that window, since its
    own start unblocks the two signals (``SIG_UNBLOCK``, whatever the mask was), which would
    let a pending Ctrl-C fall on the ignore. What is left: the mask is the main thread's, and
    the kernel may hand a Ctrl-C in those 5-20 ms to another thread of the master (OpenBLAS
    keeps some), where it is ignored and lost. So the executor starts the forkserver as it is
    made, before a command prints its first progress line, not at its first map (a Ctrl-C at an
    evaluation's first line was lost in 2 of 3 tries under load). Off the main thread, where
    handlers cannot be set, the mask is all there is."""
    from multiprocessing import forkserver

    context.set_forkserver_preload(["__main__", LIFELINE])  # "__main__" is multiprocessing's own
    if threading.current_thread() is not threading.main_thread():
        blocked = signal.pthread_sigmask(signal.SIG_BLOCK, set(MASTERS_SIGNALS))
        try:
            with _main_unneeded():
                forkserver.ensure_running()
        finally:
            signal.pthread_sigmask(signal.SIG_SETMASK, blocked)
        return
    from multiprocessing import resource_tracker

    resource_tracker.ensure_running()  # first: its spawn unblocks both signals when it is done
    blocked = signal.pthread_sigmask(signal.SIG_BLOCK, set(MASTERS_SIGNALS))
    previous = {number: signal.signal(number, signal.SIG_IGN) for number in MASTERS_SIGNALS}
    try:
        with _main_unneeded():
            forkserver.ensure_running()
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)
        signal.pthread_sigmask(signal.SIG_SETMASK, blocked)  # a pending one is delivered now


@contextlib.contextmanager
def _signals_held() -> Iterator[None]:
    """Ctrl-C and SIGTERM held while a worker is asked of the forkserver, then handled as
    usual. A ``KeyboardInterrupt`` between the request's connect and its file descriptors left
    the forkserver reading half a request: it died with a traceback on the command's stderr
    (``recvfds``), under the one ``interrupted:`` line. A signal that arrives is noted by a
    handler of its own and sent again, to this thread, once the request is whole. Only the
    main thread can set handlers; elsewhere the block runs as it is."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    held: list[int] = []
    previous = {
        number: signal.signal(number, lambda number, _frame: held.append(number))
        for number in MASTERS_SIGNALS
    }
    try:
        yield
    finally:
        for number, handler in previous.items():
            signal.signal(number, handler)
        if held:
            signal.raise_signal(held[0])


@contextlib.contextmanager
def _main_unneeded():
    """While it lasts, a main module with no file to import has no ``__file__``.

    multiprocessing hands a ``spawn`` or ``forkserver`` child the main module's path, and the
    child runs that file before anything else (the forkserver preloads it too). A script fed
    through stdin has ``__file__ == "<stdin>"``: every child failed to import it and exited
    with status 1, which reached the user as three worker deaths. Without ``__file__`` (as under
    ``python -c`` or at the prompt) multiprocessing imports no main module; the workers run
    antmorph's problems, which never needed it."""
    main = sys.modules.get("__main__")
    path = getattr(main, "__file__", None)
    if (
        path is None
        or getattr(main, "__spec__", None) is not None  # ``python -m``: imported by name
        or os.path.isfile(os.path.join(mp.process.ORIGINAL_DIR or "", path))
    ):
        yield
        return
    del main.__file__
    try:
        yield
    finally:
        main.__file__ = path


@dataclass(frozen=True)
class _Reply:
    results: list | None
    error: Exception | None = None
    remote_traceback: str = ""

    def unwrap(self) -> list:
        """The results, or the worker's exception raised here with its traceback chained."""
        if self.error is not None:
            raise self.error from WorkerError(self.remote_traceback)
        assert self.results is not None  # a reply without an error carries the results
        return self.results


@dataclass(frozen=True)
class _Message:
    key: str
    problem: bytes
    call: int
    payload: bytes


@dataclass
class _Worker:
    process: mp.process.BaseProcess
    conn: Connection
    problems: set[str] = field(default_factory=set)  # keys this worker holds
    call: int = 0  # the call whose payload it holds

    @classmethod
    def start(cls, context: mp.context.BaseContext) -> _Worker:
        conn, child_conn = context.Pipe()
        # every context get_context returns has Process; typeshed's BaseContext does not
        process = context.Process(  # type: ignore[attr-defined]
            target=_serve, args=(child_conn, os.getpid()), daemon=True
        )
        with _main_unneeded(), _signals_held():
            process.start()
        child_conn.close()
        return cls(process, conn)

    def send(self, message: _Message, items: list) -> None:
        problem = None if message.key in self.problems else message.problem
        payload = None if message.call == self.call else message.payload
        self.problems.add(message.key)
        self.call = message.call
        with contextlib.suppress(OSError):  # if it died, receive() reports it
            self.conn.send((message.key, problem, payload, items))

    def receive(self) -> _Reply | None:
        """The worker's reply to its chunk, or None if it died."""
        try:
            return self.conn.recv()
        except (EOFError, OSError):
            return None

    def death(self) -> str:
        self.process.join(timeout=5)
        return describe_death(self.process.exitcode)

    def stop(self) -> None:
        with contextlib.suppress(OSError):
            self.conn.send(None)
        self.process.join(timeout=1)
        if self.process.is_alive():
            self.process.kill()
            self.process.join()
        self.conn.close()


def _serve(conn: Connection, master_pid: int) -> None:
    """A worker's life: receive chunks, reply with results or the exception, until told to stop
    or the master is gone. Ctrl-C and SIGTERM are the master's to handle: it stops the workers."""
    for number in MASTERS_SIGNALS:
        signal.signal(number, signal.SIG_IGN)
    _die_with_parent(master_pid)
    pin_blas_threads()
    try:
        _serve_chunks(conn)
    except (EOFError, OSError):  # the master closed the pipe or died: nobody wants the reply
        os._exit(0)


def _serve_chunks(conn: Connection) -> None:
    problems: dict[str, Problem] = {}
    payload = None
    while (message := conn.recv()) is not None:
        key, problem, new_payload, items = message
        try:
            if problem is not None:
                problems[key] = pickle.loads(problem)
            if new_payload is not None:
                payload = pickle.loads(new_payload)
            reply = _Reply(run_chunk(problems[key], payload, items))
        except Exception as exc:
            reply = _Reply(None, _picklable(exc), traceback.format_exc())
        conn.send(reply)


_PARENT_POLL_S = 0.5


def _die_with_parent(master_pid: int) -> None:
    """Make this worker end when its parent does, even in the middle of a chunk.

    The parent is the master (``spawn``) or the forkserver, which exits with the master. SIGKILL
    leaves no traceback and needs no cooperation from code that is busy in a rollout. If the
    master died before the request took effect, there is nothing to wait for.
    """
    parent = os.getppid()
    if not request_parent_death_signal():
        threading.Thread(target=_watch_parent, args=(parent,), daemon=True).start()
    if not pid_exists(master_pid) or os.getppid() != parent:
        os._exit(0)


def _watch_parent(parent: int) -> None:
    """The portable fallback: once the parent has gone, this process is re-parented."""
    while os.getppid() == parent:
        time.sleep(_PARENT_POLL_S)
    os._exit(0)


def _picklable(exc: Exception) -> Exception:
    try:
        pickle.loads(pickle.dumps(exc))
    except Exception:
        return RuntimeError(f"{type(exc).__name__}: {exc}")
    return exc
