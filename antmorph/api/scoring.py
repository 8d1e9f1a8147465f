"""``antmorph.evaluate_policy``: a policy from elsewhere beside Table 1's rows.

The policy plays the protocol's episodes on the same bodies with the same episode seeds as
``antmorph evaluate`` gives a run of that seed, and its scores are stored as an external model
(:mod:`antmorph.evolution.external`): ``antmorph report``, ``compare``, ``db.table1()`` and the
figures show it as a row labelled ``(external)``, never pooled with antmorph's models.
"""

from __future__ import annotations

import importlib
import os
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from antmorph.api.client import Client
from antmorph.evolution.evaluation import (
    EvaluationProtocol,
    EvaluationResult,
    Progress,
    resolve_protocol,
    score_external,
)
from antmorph.evolution.trained import TrainedPolicy, load_policy
from antmorph.report.scores import run_scores
from antmorph.store import RunStore


@dataclass(frozen=True)
class ExternalScore:
    """What ``evaluate_policy`` stored and what it scores (the means over the protocol's
    episodes; ``None`` while the protocol is incomplete or has no such body)."""

    run_id: int
    run_name: str
    protocol: str
    added: int
    episodes: int
    needed: int
    original: float | None
    novel: float | None
    worst_novel: float | None
    result: EvaluationResult = field(repr=False, compare=False, default=None)

    @property
    def complete(self) -> bool:
        return self.episodes == self.needed


def resolve_policy(policy: Any, name: str | None) -> tuple[Any, str, str | None, str]:
    """(the policy object, its name, its content hash or None, its source) of what a user
    passed: a ``TrainedPolicy``, a policy file, ``"module:function"``, or any callable."""
    if isinstance(policy, (str, os.PathLike)) and Path(policy).suffix == ".npz":
        path = Path(policy)
        loaded = load_policy(path)
        return loaded, name or path.stem, loaded.content_hash, str(path)
    if isinstance(policy, str):
        module, _, attribute = policy.partition(":")
        if not module or not attribute:
            raise ValueError(
                f"{policy!r} is neither a policy file (.npz) nor module:function, e.g. "
                "mypolicies:walker"
            )
        if os.getcwd() not in sys.path:  # as `python -m` would: modules of the current folder
            sys.path.insert(0, os.getcwd())
        try:
            target = getattr(importlib.import_module(module), attribute)
        except (ImportError, AttributeError) as error:
            raise ValueError(f"cannot load the policy {policy!r}: {error}") from None
        return target, name or attribute, None, policy
    if isinstance(policy, TrainedPolicy):
        default = f"{policy.origin.get('run', 'policy')}-g{policy.origin.get('generation', 0)}"
        return policy, name or default, policy.content_hash, "TrainedPolicy"
    if name is None:
        raise ValueError("name= is needed for a policy given as a Python object: the row's label")
    return policy, name, None, f"python:{type(policy).__qualname__}"


def evaluate_policy(
    policy: Any,
    protocol: str | EvaluationProtocol = "quick",
    *,
    db: str | os.PathLike[str] | Client | RunStore | None = None,
    name: str | None = None,
    seed: int = 0,
    port_version: int | None = None,
    progress: Progress | None = None,
) -> ExternalScore:
    """Score ``policy`` under ``protocol`` and store the episodes in ``db`` (a path or URL,
    created if missing, or a Client opened with ``write=True``) as external run ``NAME-sSEED``.

    ``policy``: a ``TrainedPolicy``, a ``.npz`` policy file, ``"module:function"``, or any
    object with ``act(observation) -> action`` (or callable so), optionally ``reset(rng)``.
    Calling it again adds only missing episodes; several ``seed`` values give several runs of
    one external model (one Table 1 row, n = the number of seeds).
    """
    target, label, identity, source = resolve_policy(policy, name)
    if port_version is None and isinstance(target, TrainedPolicy):
        port_version = target.port_version  # the port it was trained on
    if isinstance(db, Client):
        if not db.writable:
            raise ValueError("evaluate_policy stores episodes: open the database with write=True")
        store, owned = db.store, False
    elif isinstance(db, RunStore):
        store, owned = db, False
    else:
        store, owned = RunStore(db, create=True), True
    try:
        chosen = protocol if isinstance(protocol, EvaluationProtocol) else None
        chosen = chosen or resolve_protocol(store, protocol)
        result = score_external(
            store,
            target,
            label,
            chosen,
            seed=seed,
            identity=identity,
            source=source,
            port_version=port_version,
            progress=progress,
        )
        run = store.get_run(result.run_id)
        scores = run_scores(store, run, chosen)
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
        )
    finally:
        if owned:
            store.close()
