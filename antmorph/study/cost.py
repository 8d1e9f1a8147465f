"""What a study will cost before it runs: env steps, core-hours, wall time on N cores.

Steps are upper bounds (every training episode to its time limit; a falling ant ends sooner).
Core-seconds come from this machine's measured throughput: control steps per second of one
process running training episodes of each network in the study (the policy's act + Hebbian
update included, which for the 128-64 Hebbian network costs about as much as the physics),
measured by :func:`measure_throughput` and stored with the study. Wall time on N cores is the
larger of the total work over N and the critical path: a run cannot go faster than one episode
per generation however many cores it gets, and a branch starts at its parent's merge.
"""

from __future__ import annotations

import platform
import socket
import time
from dataclasses import dataclass

import numpy as np

from antmorph.study.tasks import StudyInfo, TaskInfo

MEASURE_S = 3.0
"""Seconds of episodes per network when `study plan` measures (after a short warm-up)."""


def network_of(config: dict) -> str:
    """What decides the per-step cost of a config: model and hidden layers."""
    return f"{config['model']}:{'-'.join(map(str, config['hidden']))}"


def measure_throughput(study: StudyInfo, seconds: float = MEASURE_S) -> dict:
    """Control steps per second of one process, for each network of the study's runs."""
    from antmorph.morphology import standard
    from antmorph.presets import RunConfig
    from antmorph.rollout import EpisodeProblem
    from antmorph.training import get_protocol

    configs = {}
    for task in study.tasks:
        if task.kind in ("run", "branch"):
            configs.setdefault(network_of(task.spec["config"]), task.spec["config"])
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
            params = mean + config.sigma_init * rng.standard_normal(mean.size)
            steps += evaluate(params, episodes + 1).steps
            episodes += 1
        rates[network] = steps / (time.perf_counter() - start)
    return {"host": socket.gethostname(), "machine": platform.processor() or platform.machine(),
            "measured_at": time.time(), "seconds": seconds, "steps_per_s": rates}  # fmt: skip


@dataclass(frozen=True)
class Estimate:
    steps: dict[str, int]  # by task kind
    core_hours: float
    wall_hours: dict[int, float]  # by core count
    critical_path_hours: float

    @property
    def total_steps(self) -> int:
        return sum(self.steps.values())


def estimate(study: StudyInfo, throughput: dict, cores: list[int]) -> Estimate:
    rates = throughput["steps_per_s"]
    slowest = min(rates.values()) if rates else 1.0
    by_key = {t.key: t for t in study.tasks}

    def rate(task: TaskInfo) -> float:
        if task.kind == "evaluate":
            target = by_key[task.spec["target"]]
            return rates.get(network_of(target.spec["config"]), slowest)
        if task.kind in ("run", "branch"):
            return rates.get(network_of(task.spec["config"]), slowest)
        return slowest

    steps: dict[str, int] = {}
    core_s = 0.0
    for task in study.tasks:
        steps[task.kind] = steps.get(task.kind, 0) + task.cost_steps
        core_s += task.cost_steps / rate(task)
    critical = _critical_path_s(study, by_key, rate)
    wall = {n: max(core_s / n, critical) / 3600 for n in cores}
    return Estimate(steps, core_s / 3600, wall, critical / 3600)


def _critical_path_s(study: StudyInfo, by_key, rate) -> float:
    """The longest chain of tasks with unlimited cores: each run one episode per generation."""
    ends: dict[str, float] = {}
    episode_steps = study.settings["protocol_definition"]["max_steps"]
    for task in study.tasks:  # plan order puts every task after its dependencies
        start = 0.0
        for key in task.depends:
            other = by_key[key]
            if task.kind == "branch":  # from the merge, a fraction of the parent's way
                fraction = task.spec["merge_generation"] / other.spec["config"]["generations"]
                parent_s = _shortest_s(other, rate, episode_steps)
                start = max(start, ends[key] - parent_s * (1 - fraction))
            else:
                start = max(start, ends[key])
        ends[task.key] = start + _shortest_s(task, rate, episode_steps)
    return max(ends.values(), default=0.0)


def _shortest_s(task: TaskInfo, rate, episode_steps: int) -> float:
    """A task's duration with unlimited cores: a run does one episode per generation, an
    evaluation one episode."""
    if task.kind in ("run", "branch"):
        config = task.spec["config"]
        generations = task.cost_steps // (config["popsize"] * config["episode_steps"])
        return generations * config["episode_steps"] / rate(task)
    if task.kind == "evaluate":
        return episode_steps / rate(task)
    return 0.0
