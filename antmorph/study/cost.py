"""What a study will cost before it runs: env steps, core-hours, wall time on N cores.

Steps are upper bounds (every training episode to its time limit; a falling ant ends sooner).
Core-seconds come from this machine's measurements, stored with the study (:func:`measure`):

- control steps per second of one process running training episodes of each network in the
  study (the policy's act + Hebbian update included, which for the 128-64 Hebbian network costs
  about as much as the physics);
- the ES master's update per generation, at each population × parameter count the study's runs
  pass through (a merge halves the parameters), for the run's optimizer: what its master does
  per generation, ``travel`` + ``tell`` (OpenES's payload is four numbers and its ``tell`` the
  cost; CMA-ES's ``travel`` is its ``ask``, and with its ``tell`` an eigendecomposition of C
  every generation: 4 s at 1,920 parameters and population 500 against OpenES's 0.015 s,
  docs/models.md);
- each merge's K-Means, per rule count: a merge from 12,288 rules took 130 s under load while a
  tiny study's whole plan said 11 s, so merges are measured, not assumed negligible.

Wall time on N cores is the larger of the total work over N and the critical path: a run cannot
go faster than one episode and one ES update per generation, plus its merges, however many cores
it gets, and a branch starts at its parent's merge. Left out: the store's commit per generation
and the executor's dispatch (milliseconds, docs/study.md).
"""

from __future__ import annotations

import os
import platform
import socket
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from antmorph.store.studies import StudyInfo, TaskInfo
from antmorph.study.specs import BranchTaskSpec, EvaluateTaskSpec, task_spec, training_spec

MEASURE_S = 3.0
"""Seconds of episodes per network when `study plan` measures (after a short warm-up)."""

TELLS = 2
"""ES updates timed per population × parameter count (after one untimed); the median counts."""

MACHINE_KEYS = ("host", "cpus", "cpu_model")
"""What says a measurement belongs to this machine (an older one may lack the last two)."""


def network_of(config: dict) -> str:
    """What decides the per-step cost of a config: model and hidden layers."""
    return f"{config['model']}:{'-'.join(map(str, config['hidden']))}"


def tell_key(popsize: int, n_params: int, optimizer: str = "openes") -> str:
    """``500x61440`` for OpenES (as measurements stored before CMA-ES existed name it),
    ``cma:500x1920`` for CMA-ES."""
    size = f"{popsize}x{n_params}"
    return size if optimizer == "openes" else f"{optimizer}:{size}"


def merge_key(rules: int, width: int) -> str:
    return f"{rules}x{width}"


def this_machine() -> dict:
    """Host name, CPU count and CPU model of this machine."""
    return {"host": socket.gethostname(), "cpus": os.cpu_count(), "cpu_model": _cpu_model()}


def _cpu_model() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.partition(":")[2].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def other_machine(throughput: dict) -> str | None:
    """How the machine a measurement was made on differs from this one; None if it does not
    (fields an older measurement lacks are not compared)."""
    here = this_machine()
    differ = [
        f"{key} {throughput[key]} (here {here[key]})"
        for key in MACHINE_KEYS
        if key in throughput and throughput[key] != here[key]
    ]
    return ", ".join(differ) or None


def provenance(throughput: dict) -> str:
    """Where, when and under what load a measurement was made, in words."""
    when = time.strftime("%Y-%m-%d %H:%M", time.localtime(throughput["measured_at"]))
    machine = throughput["host"]
    if "cpus" in throughput:
        machine += f" ({throughput['cpus']} CPUs, {throughput['cpu_model']})"
    load = throughput.get("load")
    under = (
        f"load average {load[0]:.2f} / {load[1]:.2f} / {load[2]:.2f} (1, 5, 15 min; others' "
        "work lowers the throughput)"
        if load
        else "load not recorded"
    )
    return f"measured on {machine} at {when}, {under}"


# -- what the study's runs go through --------------------------------------------------------------


@dataclass(frozen=True)
class Segment:
    """Generations of a run at one parameter count, and the merge that ends them (if any)."""

    generations: int
    popsize: int
    n_params: int
    merge: tuple[int, int] | None  # (rules before, rule width) of the merge after them
    optimizer: str = "openes"

    @property
    def update(self) -> str:
        """The key of this segment's ES update in a measurement."""
        return tell_key(self.popsize, self.n_params, self.optimizer)


def segments(task: TaskInfo) -> list[Segment]:
    """A run's or branch's generations, split at its merges (a merge halves the rule count)."""
    from antmorph.evolution.config import RunConfig

    spec = training_spec(task)
    config = RunConfig.from_dict(spec.config)
    network = config.policy_spec(spec.seed)
    width = network.rule_width
    start = spec.start_generation
    popsize, optimizer = config.es.popsize, config.optimizer
    if width is None:  # a static network: its weights, and nothing to merge
        return [Segment(config.generations - start, popsize, network.num_params, None, optimizer)]
    rules = spec.rules if isinstance(spec, BranchTaskSpec) else network.n_rules
    assert rules is not None  # a network with rules has their count (PolicySpec.__post_init__)
    parts: list[Segment] = []
    generation = start
    for merge_at in [g for g in config.merge_at if g > start]:
        merge = (rules, width)
        parts.append(Segment(merge_at - generation, popsize, rules * width, merge, optimizer))
        generation, rules = merge_at, max(1, rules // 2)
    parts.append(Segment(config.generations - generation, popsize, rules * width, None, optimizer))
    return parts


def _training(study: StudyInfo) -> list[TaskInfo]:
    return [t for t in study.tasks if t.kind in ("run", "branch")]


# -- measuring -------------------------------------------------------------------------------------


def measure(study: StudyInfo, seconds: float = MEASURE_S, known: dict | None = None) -> dict:
    """This machine's throughput for the study: steps/s per network, the ES update per
    population × parameter count, the K-Means of each merge; with the machine and the load.

    ``known``: a measurement of this machine to complete rather than repeat (the updates and
    merges it lacks are measured; an older measurement has none)."""
    if known is None:
        load = os.getloadavg()
        result = {
            **this_machine(),
            "measured_at": time.time(),
            "load": list(load),
            "seconds": seconds,
            "steps_per_s": measure_steps(study, seconds),
        }
    else:
        result = dict(known)
    tells, merges = dict(result.get("tell_s", {})), dict(result.get("merge_s", {}))
    for task in _training(study):
        for part in segments(task):
            if part.update not in tells:
                tells[part.update] = measure_tell(part.popsize, part.n_params, part.optimizer)
            if part.merge is not None and merge_key(*part.merge) not in merges:
                merges[merge_key(*part.merge)] = measure_merge(*part.merge)
    return {**result, "tell_s": tells, "merge_s": merges}


def measure_steps(study: StudyInfo, seconds: float = MEASURE_S) -> dict[str, float]:
    """Control steps per second of one process, for each network of the study's runs."""
    from antmorph.env.morphology import standard
    from antmorph.evolution.config import RunConfig
    from antmorph.evolution.episode import EpisodeProblem
    from antmorph.evolution.protocols import get_protocol

    configs: dict[str, dict] = {}
    for task in _training(study):
        stored = training_spec(task).config
        configs.setdefault(network_of(stored), stored)
    rates = {}
    for network, data in configs.items():
        config = RunConfig.from_dict(data)
        spec = config.policy_spec(0)
        problem = EpisodeProblem.of_protocol(
            get_protocol(config.training_protocol), spec, standard(), config.episode_steps
        )
        evaluate = problem.build()
        rng = np.random.default_rng(0)
        mean = rng.normal(0.0, config.init_std, spec.num_params)
        evaluate(mean, 0)  # warm-up: numba's compile or cache load is not throughput
        steps, episodes, start = 0, 0, time.perf_counter()
        while time.perf_counter() - start < seconds:
            params = mean + config.es.sigma_init * rng.standard_normal(mean.size)
            steps += evaluate(params, episodes + 1).steps
            episodes += 1
        rates[network] = steps / (time.perf_counter() - start)
    return rates


def measure_tell(popsize: int, n_params: int, optimizer: str = "openes") -> float:
    """Seconds of one ES update at this population and parameter count (median of TELLS, after
    one untimed): what the optimizer's master does per generation, ``travel`` (OpenES: a
    payload; CMA-ES: its ``ask``) and ``tell`` (full covariance or diagonal as a run of that
    size has it), with the registry's optimizer of that name and default settings."""
    from antmorph.evolution import optimizers
    from antmorph.evolution.es import ESSettings

    fitness = np.random.default_rng(0).normal(size=popsize)
    es = optimizers.build(optimizer, 0, ESSettings(popsize=popsize))
    state = es.init(n_params, init_std=0.1)

    def update() -> None:
        nonlocal state
        es.travel(state)
        state = es.tell(state, fitness).state

    update()
    times = []
    for _ in range(TELLS):
        start = time.perf_counter()
        update()
        times.append(time.perf_counter() - start)
    return float(np.median(times))


def measure_merge(rules: int, width: int) -> float:
    """Seconds of the merge of ``rules`` N(0, 0.1²) rules into half as many, with the merge's
    K-Means settings on one thread: one of its ``n_init`` runs is timed and counted ``n_init``
    times (the runs differ only in their seeding; one alone keeps `study plan` to seconds)."""
    from sklearn.cluster import KMeans
    from threadpoolctl import threadpool_limits

    from antmorph.policies.merge import KMEANS_SETTINGS

    table = np.random.default_rng(0).normal(0.0, 0.1, (rules, width))
    once = {**KMEANS_SETTINGS, "n_init": 1}
    with threadpool_limits(limits=1):
        KMeans(n_clusters=max(1, min(8, rules // 2)), random_state=0, **once).fit(table[:16])
        start = time.perf_counter()
        KMeans(n_clusters=max(1, rules // 2), random_state=0, **once).fit(table)
        elapsed = time.perf_counter() - start
    return elapsed * KMEANS_SETTINGS["n_init"]


def missing(study: StudyInfo, throughput: dict) -> bool:
    """Whether a stored measurement lacks an ES update or a merge the study needs."""
    tells, merges = throughput.get("tell_s", {}), throughput.get("merge_s", {})
    return any(
        p.update not in tells or (p.merge is not None and merge_key(*p.merge) not in merges)
        for task in _training(study)
        for p in segments(task)
    )


# -- the estimate ----------------------------------------------------------------------------------


@dataclass(frozen=True)
class Estimate:
    steps: dict[str, int]  # by task kind
    core_hours: float  # everything, the masters' updates and the merges included
    update_hours: float  # of which the ES masters' updates
    merge_hours: float  # of which the merges' K-Means
    wall_hours: dict[int, float]  # by core count
    critical_path_hours: float

    @property
    def total_steps(self) -> int:
        return sum(self.steps.values())


class _Costs:
    """Seconds of a study's pieces from a measurement."""

    def __init__(self, study: StudyInfo, throughput: dict) -> None:
        self.rates = throughput["steps_per_s"]
        self.slowest = min(self.rates.values()) if self.rates else 1.0
        self.tells = throughput.get("tell_s", {})
        self.merges = throughput.get("merge_s", {})
        self.by_key = {t.key: t for t in study.tasks}

    def rate(self, task: TaskInfo) -> float:
        if task.kind == "evaluate":
            spec = task_spec(task)
            assert isinstance(spec, EvaluateTaskSpec)  # a task's kind names its spec's class
            task = self.by_key[spec.target]
        if task.kind in ("run", "branch"):
            return self.rates.get(network_of(training_spec(task).config), self.slowest)
        return self.slowest

    def tell(self, part: Segment) -> float:
        return self.tells.get(part.update, 0.0)

    def merge(self, part: Segment) -> float:
        return 0.0 if part.merge is None else self.merges.get(merge_key(*part.merge), 0.0)

    def generation(self, task: TaskInfo, part: Segment) -> float:
        """One generation with unlimited cores: one episode, then the master's update."""
        return training_spec(task).config["episode_steps"] / self.rate(task) + self.tell(part)

    def until(self, task: TaskInfo, generation: int | None = None) -> float:
        """A run's or branch's seconds with unlimited cores, to the merge after ``generation``
        generations (committed with that generation), or to its end."""
        seconds, at = 0.0, training_spec(task).start_generation
        for part in segments(task):
            if generation is not None and at >= generation:
                break
            seconds += part.generations * self.generation(task, part) + self.merge(part)
            at += part.generations
        return seconds


def estimate(
    study: StudyInfo, throughput: dict, cores: list[int], done: frozenset[str] = frozenset()
) -> Estimate:
    """The study's cost; tasks in ``done`` cost nothing (what is left of a study under way)."""
    costs = _Costs(study, throughput)
    steps: dict[str, int] = {}
    core_s = update_s = merge_s = 0.0
    for task in study.tasks:
        steps[task.kind] = steps.get(task.kind, 0) + task.cost_steps
        if task.key in done:
            continue
        core_s += task.cost_steps / costs.rate(task)
        if task.kind in ("run", "branch"):
            for part in segments(task):
                update_s += part.generations * costs.tell(part)
                merge_s += costs.merge(part)
    core_s += update_s + merge_s
    critical = _critical_path_s(study, costs, done)
    wall = {n: max(core_s / n, critical) / 3600 for n in cores}
    return Estimate(steps, core_s / 3600, update_s / 3600, merge_s / 3600, wall, critical / 3600)


def _critical_path_s(study: StudyInfo, costs: _Costs, done: frozenset[str]) -> float:
    """The longest chain of tasks with unlimited cores: each run one episode and one ES update
    per generation, and its merges; a branch starts at its parent's merge."""
    starts: dict[str, float] = {}
    ends: dict[str, float] = {}
    episode_steps = study.settings["protocol_definition"]["max_steps"]
    for task in study.tasks:  # plan order puts every task after its dependencies
        start = 0.0
        for key in task.depends:
            other = costs.by_key[key]
            if task.kind == "branch":  # from the merge, part of the parent's way
                at = starts[key] + (
                    0.0 if key in done else costs.until(other, training_spec(task).start_generation)
                )
                start = max(start, at)
            else:
                start = max(start, ends[key])
        starts[task.key] = start
        ends[task.key] = start + (
            0.0 if task.key in done else _shortest_s(task, costs, episode_steps)
        )
    return max(ends.values(), default=0.0)


def _shortest_s(task: TaskInfo, costs: _Costs, episode_steps: int) -> float:
    """A task's duration with unlimited cores: a run its generations and merges, an evaluation
    one episode."""
    if task.kind in ("run", "branch"):
        return costs.until(task)
    if task.kind == "evaluate":
        return episode_steps / costs.rate(task)
    return 0.0
