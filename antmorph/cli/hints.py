"""What a command suggests next, fitted to what it was run on.

After a run trains, ``next: antmorph evaluate RUN`` once suggested the paper's protocol for every
run: for the demo, 3,100 episodes of 1,000 steps (about four minutes on two cores), nine times
what its training cost, and a ``report`` then empty under the protocol its runs were never
scored with. The hint names the protocol that fits the run, and ``report`` says where the
evaluations are when its protocol has none.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

from antmorph.text import command


def fitting_protocol(config: Mapping[str, Any]) -> str:
    """``paper`` for a run whose training cost at least the env steps of the paper's protocol
    (3,100 episodes × 1,000 steps), ``quick`` (a tenth of them) for a shorter one: scoring a
    run should not cost more than training it did (the demo trains 360,000 steps)."""
    from antmorph.evolution.config import RunConfig
    from antmorph.evolution.evaluation import PAPER

    try:
        run = RunConfig.from_dict(dict(config))
    except (TypeError, ValueError):  # a config of the API's own: the default protocol
        return PAPER.name
    trained = run.generations * run.es.popsize * run.episode_steps
    return PAPER.name if trained >= PAPER.size * PAPER.max_steps else "quick"


def evaluate_command(run_id: int, config: Mapping[str, Any]) -> str:
    """``antmorph evaluate RUN`` under the protocol that fits the run (``--protocol quick`` for
    a short one; the paper's is the command's default)."""
    protocol = fitting_protocol(config)
    extra = () if protocol == "paper" else ("--protocol", protocol)
    return command("evaluate", run_id, *extra)


def other_protocols(
    protocol: str, evaluated: Iterable[str | None], arguments: Iterable[str] = ()
) -> str | None:
    """Where a report under ``protocol`` counts no run, but its runs were scored under others:
    a line naming them and the command for the first (``evaluated``: the protocols of the runs'
    evaluations; ``arguments``: the report's own, its RUNs and --preset); None where there is
    nothing else to point to."""
    others = sorted({p for p in evaluated if p and p != protocol})
    if not others:
        return None
    named = ", ".join(others)
    hint = command("report", *arguments, "--protocol", others[0])
    return (
        f"no run is scored under protocol {protocol}; the runs have evaluations under {named}: "
        f"`{hint}`"
    )
