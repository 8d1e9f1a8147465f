"""Executors: identical results everywhere, problems built once per worker, dead workers recovered.

Real worker processes and a real local Ray instance; nothing is mocked.
"""

from __future__ import annotations

import numpy as np
import pytest
from toy import (
    BlasThreads,
    Echo,
    KillsWorker,
    NoisyQuadratic,
    RaisesAt,
    ToyOutcome,
    WorkerIdentity,
)

from antmorph.evolution.es import ESSettings, OpenES
from antmorph.evolution.generation import GenerationPayload, GenerationProblem, run_generation
from antmorph.exec import PoolExecutor, SerialExecutor, WorkerDeathError
from antmorph.exec.base import guided_chunks
from antmorph.exec.ray_executor import RayExecutor

ES = OpenES(seed=7, settings=ESSettings(popsize=24))
TOY = NoisyQuadratic(dim=6, steps=2)


@pytest.fixture(scope="module")
def ray_executor():
    with RayExecutor(workers=2) as executor:
        yield executor


@pytest.fixture
def executor(request, name):
    """The executor that the test's ``name`` parameter names; Ray starts only for the ray
    cases (marked ``ray``), so ``-m "not ray"`` starts no Ray at all."""
    if name == "serial":
        return SerialExecutor()
    return request.getfixturevalue({"pool": "pool", "ray": "ray_executor"}[name])


RAY = pytest.param("ray", marks=[pytest.mark.ray, pytest.mark.xdist_group("ray_executor")])
"""The ray case of a test, on the module's one Ray executor (one worker builds it)."""


@pytest.fixture(scope="module")
def pool():
    with PoolExecutor(workers=2) as executor:
        yield executor


def evolve(executor, generations: int = 3) -> tuple[list[np.ndarray], bytes]:
    state, history = ES.init(6, init_std=0.1), []
    for _ in range(generations):
        generation = run_generation(executor, ES, state, TOY)
        history.append(generation.fitness)
        state = generation.state
    return history, state.to_bytes()


def payload_and_expected() -> tuple[GenerationPayload, list]:
    state = ES.init(6, init_std=0.1)
    payload = GenerationPayload(state.mean, state.sigma, ES.seed, state.generation, ES.popsize)
    return payload, SerialExecutor().map(GenerationProblem(TOY), payload, range(ES.popsize))


class FallsOverSometimes:
    """An evaluator whose episodes blow up (NaN) for a third of the seeds."""

    key = "falls-over-sometimes"

    def build(self):
        return lambda params, seed: ToyOutcome(np.nan if seed % 3 == 0 else -seed % 7, 1)


def test_nonfinite_fitness_is_counted_through_a_generation():
    state = ES.init(6)
    generation = run_generation(SerialExecutor(), ES, state, FallsOverSometimes())
    assert generation.nonfinite == np.isnan(generation.fitness).sum() > 0
    assert np.all(np.isfinite(generation.state.mean))


def test_guided_chunks_cover_the_items_in_order_and_shrink():
    chunks = list(guided_chunks(500, 4))
    assert [i for chunk in chunks for i in chunk] == list(range(500))
    sizes = [len(chunk) for chunk in chunks]
    assert sizes == sorted(sizes, reverse=True) and sizes[-1] == 1


@pytest.mark.ray
@pytest.mark.xdist_group("ray_executor")
def test_every_executor_gives_the_serial_results(pool, ray_executor):
    expected_fitness, expected_state = evolve(SerialExecutor())
    with PoolExecutor(workers=1) as single:
        runs = {"pool-1": evolve(single), "pool-2": evolve(pool), "ray-2": evolve(ray_executor)}
    for name, (fitness, state) in runs.items():
        np.testing.assert_array_equal(np.stack(fitness), np.stack(expected_fitness), err_msg=name)
        assert state == expected_state, name


@pytest.mark.parametrize("name", ["pool", RAY])
def test_workers_build_once_and_run_one_blas_thread(name, executor):
    first = executor.map(WorkerIdentity(), None, range(20))
    second = executor.map(WorkerIdentity(), None, range(20))
    assert {builds for _, builds in first + second} == {1}
    assert set(executor.map(BlasThreads(), None, range(8))) == {1}


@pytest.mark.parametrize("name", ["pool", RAY])
def test_a_killed_worker_is_replaced_and_its_chunk_rerun(name, executor, tmp_path):
    payload, expected = payload_and_expected()
    once = KillsWorker(GenerationProblem(TOY), item=13, marker=str(tmp_path / "killed"))
    assert executor.map(once, payload, range(ES.popsize)) == expected
    assert (tmp_path / "killed").exists()


@pytest.mark.parametrize("name", ["pool", RAY])
def test_a_problem_that_always_kills_fails_clearly(name, executor):
    payload, expected = payload_and_expected()
    always = KillsWorker(GenerationProblem(TOY), item=13)
    with pytest.raises(WorkerDeathError, match="3 .* died running problem 'kills-worker"):
        executor.map(always, payload, range(ES.popsize))
    assert executor.map(GenerationProblem(TOY), payload, range(ES.popsize)) == expected


def test_pool_names_the_signal():
    with (
        PoolExecutor(workers=1, max_deaths=1) as executor,
        pytest.raises(WorkerDeathError, match="killed by SIGKILL"),
    ):
        executor.map(KillsWorker(Echo(), item=0), None, [0])


@pytest.mark.parametrize("name", ["serial", "pool", RAY])
def test_a_problem_error_surfaces_and_the_executor_goes_on(name, executor):
    with pytest.raises(ValueError, match="bad item 3"):
        executor.map(RaisesAt(3), None, range(10))
    assert executor.map(Echo(), None, range(10)) == list(range(10))


# -- workers die with their master, at every moment (real `antmorph` processes) ---------------

BOUND_S = 10.0
"""How long the workers may outlive their master before the test calls it a failure: generous,
so that this is no timing test; the times measured are printed (pytest -s)."""


def _family(master: int) -> list[int]:
    """The master's forkserver, its workers and multiprocessing's resource tracker."""
    from processes import descendants

    return descendants(master)


def _finished_run(db, cli) -> None:
    quick = [
        "--preset",
        "demo",
        "--generations",
        "1",
        "--popsize",
        "4",
        "--episode-steps",
        "20",
        "--set",
        "n_rules=16",
        "--merge-at",
        "none",
        "--executor",
        "serial",
        "--quiet",
    ]
    assert cli("run", *quick, "--name", "done", "--db", db).exit_code == 0


@pytest.mark.e2e
@pytest.mark.parametrize("moment", ["workers appear", "generation 0", "evaluate"])
def test_workers_die_with_their_master_killed_at_any_moment(tmp_path, cli, moment):
    import os
    import signal

    from processes import SLOW, committed, gone_within, has_loaded, query, start, wait_until
    from processes import workers as pool_workers

    db = tmp_path / "runs.db"
    if moment == "evaluate":
        _finished_run(db, cli)
        master = start(
            "evaluate",
            "done",
            "--protocol",
            "two-chunks",
            "--morphologies",
            "standard,FL-0.35",
            "--episodes",
            "100",
            "--episode-steps",
            "30",
            "--workers",
            "2",
            "--quiet",
            db=db,
        )
        wait_until(
            lambda: query(db, "SELECT count(*) FROM evaluations")[0][0] >= 100,
            master,
            "the first committed chunk",
        )
    else:
        master = start("run", *SLOW, "--generations", "3", "--workers", "2", db=db)
        wait_until(lambda: pool_workers(master.pid), master, "a worker")
        if moment == "generation 0":  # every worker has loaded MuJoCo: it is rolling out
            wait_until(
                lambda: (
                    len(ws := pool_workers(master.pid)) == 2
                    and all(has_loaded(w, "mujoco") for w in ws)
                ),
                master,
                "busy workers",
            )
            assert committed(db) == 0
    family = _family(master.pid)
    os.kill(master.pid, signal.SIGKILL)
    master.wait(timeout=60)
    took = gone_within(family, BOUND_S)
    print(
        f"\n{moment}: master SIGKILLed; its {len(family)} processes (forkserver, workers, "
        f"resource tracker) gone after {took if took is None else f'{took:.3f} s'}"
    )
    assert took is not None, f"{[p for p in family if os.path.exists(f'/proc/{p}')]} outlived it"
    assert "Traceback" not in master.stderr.read()


@pytest.mark.e2e
def test_a_worker_still_starting_dies_with_its_master(tmp_path):
    """Frozen (SIGSTOP) halfway through its imports, before any code of its own runs, a worker
    still dies when its master is killed: the kernel's parent-death signal was asked for at the
    fork. (Asked for only once the worker had imported everything, it stayed, stopped, for ever.)"""
    import os
    import signal

    from processes import SLOW, gone_within, has_loaded, running, start, stop, wait_until
    from processes import workers as pool_workers

    master = start("run", *SLOW, "--generations", "3", "--workers", "1", db=tmp_path / "r.db")
    worker = wait_until(lambda: next(iter(pool_workers(master.pid)), None), master, "a worker")
    wait_until(lambda: has_loaded(worker, "_multiarray_umath"), master, "numpy in the worker")
    stop(worker)
    try:
        assert not has_loaded(worker, "libmujoco")  # still importing
        os.kill(master.pid, signal.SIGKILL)
        master.wait(timeout=60)
        assert gone_within([worker], BOUND_S) is not None, "the stopped worker outlived its master"
    finally:
        if running(worker):
            os.kill(worker, signal.SIGKILL)


ABANDONED_START = """
import os, signal, sys, time
from multiprocessing import forkserver, get_context
from multiprocessing.connection import wait

from antmorph.exec.pool import _start_forkserver

_start_forkserver(get_context("forkserver"))
reader, writer = forkserver._forkserver.connect_to_new_process([])
child = forkserver.read_signed(reader)
if "--ctrl-c" in sys.argv:  # Ctrl-C reaches the child (the whole process group) as it starts
    os.kill(child, signal.SIGINT)
    time.sleep(0.2)
os.close(writer)  # what a master does when Ctrl-C lands as it starts a worker: nothing sent
print(child, forkserver.read_signed(reader))  # the child's pid, then its exit code
"""


@pytest.mark.parametrize("ctrl_c", [False, True], ids=["abandoned", "ctrl-c and abandoned"])
def test_a_worker_abandoned_before_it_got_its_process_exits_without_a_traceback(ctrl_c):
    """Ctrl-C reaching a master while it starts a worker (the master closes the pipe before
    sending the process to run, and the worker gets the SIGINT too) leaves the master's one line
    alone on stderr: the forkserver's child used to print an ``EOFError: Ran out of input``
    traceback (seen in CI) and, under the SIGINT, a ``KeyboardInterrupt`` one (seen under load;
    both in test_cli_errors.py's Ctrl-C test). Driven here at exactly that moment, by hand."""
    import subprocess
    import sys

    from processes import default_sigint

    done = subprocess.run(
        [sys.executable, "-c", ABANDONED_START, *(["--ctrl-c"] if ctrl_c else [])],
        capture_output=True,
        text=True,
        timeout=120,
        preexec_fn=default_sigint,  # Ctrl-C as a terminal's program has it
    )
    assert done.returncode == 0, done.stderr
    child, code = map(int, done.stdout.split())
    assert child > 0 and code != 0  # it ran, found nothing to run, and exited
    assert done.stderr == ""


IGNORES_CTRL_C = """
import os, signal, time
from multiprocessing import forkserver, get_context
from pathlib import Path

from antmorph.exec.pool import _start_forkserver


def ignored(pid):
    status = Path(f"/proc/{pid}/status").read_text()
    line = next(row for row in status.splitlines() if row.startswith("SigIgn"))
    return bool(int(line.split()[1], 16) & (1 << (signal.SIGINT - 1)))


assert signal.getsignal(signal.SIGINT) is signal.default_int_handler
_start_forkserver(get_context("forkserver"))
print(signal.getsignal(signal.SIGINT) is signal.default_int_handler)  # the master's, back
reader, writer = forkserver._forkserver.connect_to_new_process([])
child = forkserver.read_signed(reader)
time.sleep(0.3)  # the child has restored the forkserver's dispositions and waits for its work
print(ignored(forkserver._forkserver._forkserver_pid), ignored(child))
os.close(writer)
forkserver.read_signed(reader)
"""


def test_the_forkserver_and_its_workers_ignore_ctrl_c_from_their_first_step():
    """SIGINT is ignored in the forkserver and in a child it has just forked, before that child
    has received anything (their /proc status), and the master's own Ctrl-C handling is back
    once the forkserver runs; in a process that starts with Ctrl-C as a terminal's program has
    it. (A child used to restore Python's KeyboardInterrupt handler: a Ctrl-C while a worker
    was still starting printed a traceback under the master's one line.)"""
    import subprocess
    import sys

    from processes import default_sigint

    done = subprocess.run(
        [sys.executable, "-c", IGNORES_CTRL_C],
        capture_output=True,
        text=True,
        timeout=120,
        preexec_fn=default_sigint,
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.split() == ["True", "True", "True"]


def test_two_runs_on_serial_executors_in_two_threads_share_no_built_episode(tmp_path):
    """A study's concurrent slots with ``--executor serial`` train in threads of one process; two
    runs of one network, body and length have problems with one key, and a built Episode is not
    thread-safe: each thread builds its own, so each run equals itself trained alone."""
    import threading

    from antmorph.evolution import loop
    from antmorph.evolution.config import RunConfig
    from antmorph.exec import SerialExecutor
    from antmorph.store import RunStore

    config = RunConfig.of("static", hidden=(4, 4), generations=3, popsize=6, episode_steps=60)

    def train(path, seed):
        with RunStore(path) as db, SerialExecutor() as ex:
            run = loop.start(db, config, seed, ex, name=f"s{seed}")
            return db.generations(run).fitness.tobytes()

    alone = {seed: train(tmp_path / f"alone-{seed}.db", seed) for seed in (1, 2)}
    together = {}
    threads = [
        threading.Thread(target=lambda s=s: together.update({s: train(tmp_path / f"t-{s}.db", s)}))
        for s in (1, 2)
    ]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    assert together == alone
