"""``antmorph.evaluate_policy``: a policy from elsewhere beside Table 1's rows.

The policy plays the protocol's episodes on the same bodies with the same episode seeds as
``antmorph evaluate`` gives a run of that seed, and its scores are stored as an external model
(:mod:`antmorph.evolution.external`): ``antmorph report``, ``compare``, ``db.table1()`` and the
figures show it as a row labelled ``(external)``, never pooled with antmorph's models.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from antmorph.api.client import Client
from antmorph.api.policies import ExternalPolicy, resolve_policy
from antmorph.env.morphology import Morphology, by_name
from antmorph.errors import ConfigError
from antmorph.evolution.evaluation import (
    PAPER_STEPS,
    EvaluationProtocol,
    EvaluationResult,
    Progress,
    resolve_protocol,
    score_external,
)
from antmorph.report.scores import RunScores, run_scores
from antmorph.store import RunStore
from antmorph.store.engine import database_url, sqlite_file


@dataclass(frozen=True)
class ExternalScore:
    """What ``evaluate_policy`` stored and what it scores (the means over the protocol's
    episodes; ``None`` while the protocol is incomplete or has no such body). ``run_id`` is
    None when nothing was stored (``db=None``); ``run_name`` is then the name it would have."""

    run_id: int | None
    run_name: str
    protocol: str
    added: int
    episodes: int
    needed: int
    original: float | None
    novel: float | None
    worst_novel: float | None
    result: EvaluationResult | None = field(repr=False, compare=False, default=None)
    scores: RunScores | None = field(repr=False, compare=False, default=None)
    """The run's scores as ``antmorph evaluate`` prints them (per body, episodes stored)."""

    @property
    def complete(self) -> bool:
        return self.episodes == self.needed


MEMORY = "sqlite://"
"""Where ``db=None`` scores: a database in memory, gone with the call (nothing stored)."""


def evaluate_policy(
    policy: Any,
    protocol: str | EvaluationProtocol | None = None,
    *,
    db: str | os.PathLike[str] | Client | RunStore | None = None,
    name: str | None = None,
    seed: int = 0,
    port_version: int | None = None,
    progress: Progress | None = None,
    n_episodes: int | None = None,
    body: str | Morphology = "standard",
    steps: int | None = None,
    return_episode_scores: bool = False,
) -> ExternalScore | tuple[float, float] | tuple[list[float], list[int]]:
    """Score ``policy`` under ``protocol`` (``"quick"`` by default) and store the episodes in
    ``db`` (a path or URL, created if missing, or a Client opened with ``write=True``) as
    external run ``NAME-sSEED``; with ``db=None``, score it and store nothing (no file is made;
    the protocol is then a built-in name or an ``EvaluationProtocol``).

    ``policy``: a ``TrainedPolicy``, a ``.npz`` policy file, ``"module:function"``, or any
    object with ``act(observation) -> action`` (or callable so), optionally ``reset(seed)``
    (called with each episode's seed). Calling it again adds only missing episodes; several
    ``seed`` values give several runs of one external model (one Table 1 row, n = the number of
    seeds). ``port_version``: the port it plays on (default: a policy file's own, else the
    latest); one policy on two ports is two models. A policy that raises or returns NaN in its
    first episodes stores nothing and leaves no new file (``external.PolicyError``).

    With ``n_episodes``, the quick check of Stable-Baselines3's ``evaluate_policy``: the
    policy plays episodes 0 … n_episodes - 1 of ``body`` (standard: the training reward;
    another: distance) for ``steps`` steps (1,000 by default), the same episodes a protocol of
    that body plays, stores nothing, and returns ``(mean, std)`` of their scores (``np.std``,
    as SB3), or with ``return_episode_scores`` ``(scores, lengths)``, as SB3's
    ``return_episode_rewards``. It takes no ``protocol`` and no ``db``.
    """
    if n_episodes is not None:
        if protocol is not None or db is not None:
            raise ConfigError(
                "n_episodes= is the quick check: it plays one body's episodes and stores "
                "nothing; give protocol= (and db= to store) instead for a protocol's scores"
            )
        return _quick(
            resolve_policy(policy, name or "policy", port_version),
            _episodes(n_episodes),
            body,
            steps,
            seed,
            progress,
            return_episode_scores,
        )
    if body != "standard" or steps is not None or return_episode_scores:
        raise ConfigError("body=, steps= and return_episode_scores= go with n_episodes=")
    protocol = "quick" if protocol is None else protocol
    resolved = resolve_policy(policy, name, port_version)  # before any database is touched
    if isinstance(db, Client):
        if not db.writable:
            raise ConfigError("evaluate_policy stores episodes: open the database with write=True")
        return score_policy(db.store, resolved, protocol, seed=seed, progress=progress)
    if isinstance(db, RunStore):
        return score_policy(db, resolved, protocol, seed=seed, progress=progress)
    if db is None:
        with RunStore(MEMORY) as memory:
            score = score_policy(memory, resolved, protocol, seed=seed, progress=progress)
        return replace(score, run_id=None)
    url = database_url(db)
    path = sqlite_file(url)
    with ExitStack() as opened:
        store: RunStore | Callable[[], RunStore]
        if path is not None and not path.exists():  # made once the first episodes have played
            store = lambda: opened.enter_context(RunStore(url, create=True))  # noqa: E731
        else:
            store = opened.enter_context(RunStore(url, create=True))
        return score_policy(store, resolved, protocol, seed=seed, progress=progress)


def _quick(
    policy: ExternalPolicy,
    n_episodes: int,
    body: str | Morphology,
    steps: int | None,
    seed: int,
    progress: Progress | None,
    return_episode_scores: bool,
) -> tuple[float, float] | tuple[list[float], list[int]]:
    """``evaluate_policy(..., n_episodes=N)``: a protocol of one body and N episodes, scored in
    a database in memory (so the episodes are a protocol's, played as every score is)."""
    chosen = by_name(body) if isinstance(body, str) else body
    if not isinstance(chosen, Morphology):
        raise TypeError(f"body must be a body name or a Morphology, got {body!r}")
    length = PAPER_STEPS if steps is None else _episodes(steps, "steps")
    protocol = EvaluationProtocol(f"{n_episodes}-episodes", (chosen,), n_episodes, length)
    with RunStore(MEMORY) as memory:
        played = score_policy(memory, policy, protocol, seed=seed, progress=progress).result
    assert played is not None  # score_policy's ExternalScore carries its result
    scores = [episode.score for episode in played.episodes]
    if return_episode_scores:
        return scores, [episode.steps for episode in played.episodes]
    return float(np.mean(scores)), float(np.std(scores))


def _episodes(value: Any, what: str = "n_episodes") -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
        raise ConfigError(f"{what} must be a positive integer, got {value!r}")
    return int(value)


def score_policy(
    store: RunStore | Callable[[], RunStore],
    policy: ExternalPolicy,
    protocol: str | EvaluationProtocol,
    *,
    seed: int = 0,
    progress: Progress | None = None,
    began: Callable[[int, str], None] | None = None,
) -> ExternalScore:
    """``evaluate_policy`` and ``antmorph evaluate --policy`` on a resolved policy: ``store``
    is the database, or the function that creates it once there is something to store
    (:func:`antmorph.evolution.evaluation.score_external`, which tells ``began`` the run's id
    and name once there is one)."""
    existing = store if isinstance(store, RunStore) else None
    chosen = (
        protocol
        if isinstance(protocol, EvaluationProtocol)
        else resolve_protocol(existing, protocol)
    )
    opened: list[RunStore] = []

    def created() -> RunStore:
        assert not isinstance(store, RunStore)  # handed over only when there is no store yet
        opened.append(store())
        return opened[0]

    result = score_external(
        existing or created,
        policy.target,
        policy.name,
        chosen,
        seed=seed,
        identity=policy.identity,
        source=policy.source,
        port_version=policy.port_version,
        progress=progress,
        began=began,
    )
    target = existing or opened[0]
    run = target.get_run(result.run_id)
    scores = run_scores(target, run, chosen)
    return ExternalScore(
        run.id,
        run.name,
        chosen.name,
        result.added,
        len(result.episodes),
        chosen.size,
        scores.original,
        scores.novel,
        scores.worst_novel,
        result,
        scores,
    )
