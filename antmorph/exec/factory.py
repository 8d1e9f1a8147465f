"""An executor by name (``pool``, ``serial``, ``ray``) and a worker count: what ``--executor`` and
``--workers`` ask for on the command line, and ``executor=``/``workers=`` from Python.

Results never depend on the choice or the count (:mod:`antmorph.exec.base`); what this module
refuses is a count that only costs memory and time.
"""

from __future__ import annotations

from collections.abc import Callable

from antmorph.errors import ConfigError
from antmorph.exec.base import Executor, available_cores
from antmorph.text import plural

EXECUTORS = ("pool", "serial", "ray")
"""The executor kinds: worker processes, this process, Ray."""

WORKERS_PER_CORE_LIMIT = 4
"""More pool workers than this per core is refused: each is a process with its own MuJoCo and
numba state (about 70 MB), and past one per core they only take turns (issue 10 measured
--workers 1000 on 2 cores: 3.8 GB and 14× slower). Results never depend on the count."""

Warn = Callable[[str], None]


def make_executor(
    kind: str,
    workers: int | None,
    ray_address: str | None,
    *,
    warn: Warn,
    option: str = "--workers",
) -> Executor:
    """The executor of ``kind`` with ``workers`` (``None``: one per core). ``option`` is how the
    caller's user spells the worker count in a message (``--workers``, ``workers=``)."""
    if kind not in EXECUTORS:
        raise ConfigError(f"unknown executor {kind!r}; choose from {', '.join(EXECUTORS)}")
    if kind == "serial":
        from antmorph.exec.serial import SerialExecutor

        return SerialExecutor()
    if kind == "ray":
        try:
            from antmorph.exec.ray_executor import RayExecutor
        except ImportError:
            raise ConfigError("the ray executor needs Ray: pip install 'antmorph[ray]'") from None
        return RayExecutor(workers=workers, address=ray_address)
    from antmorph.exec.pool import PoolExecutor

    return PoolExecutor(check_workers(workers, warn=warn, option=option))


def check_workers(workers: int | None, *, warn: Warn, option: str = "--workers") -> int | None:
    """Pool workers beyond the cores here cost memory and time for nothing (a Ray cluster has
    its own cores, so this is for the pool only)."""
    if workers is None:
        return None
    shown = f"{option} {workers}" if option.startswith("--") else f"{option}{workers}"
    cores = available_cores()
    limit = WORKERS_PER_CORE_LIMIT * cores
    if workers > limit:
        raise ConfigError(
            f"{shown} on {plural(cores, 'core')}: at most {limit} "
            f"({WORKERS_PER_CORE_LIMIT} per core); more only cost memory and time, and results do "
            "not depend on the count"
        )
    if workers > cores:
        warn(
            f"{shown} on {plural(cores, 'core')}: the extra workers take turns and "
            "cost memory; results do not depend on the count"
        )
    return workers
