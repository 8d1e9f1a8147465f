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
from collections.abc import Callable
from contextlib import ExitStack
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from antmorph.api.client import Client
from antmorph.env.morphology import check_port_version
from antmorph.evolution.baselines import PREFIX as BASELINE
from antmorph.evolution.baselines import baseline
from antmorph.evolution.evaluation import (
    EvaluationProtocol,
    EvaluationResult,
    Progress,
    resolve_protocol,
    score_external,
)
from antmorph.evolution.external import function_identity
from antmorph.evolution.trained import TrainedPolicy, load_policy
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
    result: EvaluationResult = field(repr=False, compare=False, default=None)
    scores: RunScores = field(repr=False, compare=False, default=None)
    """The run's scores as ``antmorph evaluate`` prints them (per body, episodes stored)."""

    @property
    def complete(self) -> bool:
        return self.episodes == self.needed


@dataclass(frozen=True)
class ExternalPolicy:
    """A policy from elsewhere as a user passed it, resolved: the object that plays, the name of
    its row, its identity (``sha256:…``, ``function:MODULE:FUNCTION``, ``name:NAME``: see
    :mod:`antmorph.evolution.external`), where it came from, and the port it plays on (None:
    the latest)."""

    target: Any
    name: str
    identity: str
    source: str
    port_version: int | None


def resolve_policy(
    policy: Any, name: str | None, port_version: int | None = None
) -> ExternalPolicy:
    """What a user passed (a ``TrainedPolicy``, a policy file, ``"module:function"``, or any
    callable) resolved and checked, before any database is opened: a damaged file, a module
    that does not import or an unknown port is a ValueError in one line that touches nothing.
    A policy file or a ``TrainedPolicy`` plays on the port it was trained on unless
    ``port_version`` says otherwise."""
    if port_version is not None:
        if isinstance(port_version, bool) or not isinstance(port_version, int):
            raise ValueError(f"port_version must be an integer, got {port_version!r}")
        check_port_version(port_version)
    if isinstance(policy, (str, os.PathLike)) and Path(policy).suffix == ".npz":
        path = Path(policy)
        loaded = load_policy(path)
        port = loaded.port_version if port_version is None else port_version
        return ExternalPolicy(
            loaded, name or path.stem, f"sha256:{loaded.content_hash}", str(path), port
        )
    if isinstance(policy, str) and (built_in := baseline(policy)) is not None:
        name_of = policy[len(BASELINE) :]
        return ExternalPolicy(built_in, name or name_of, policy, policy, port_version)
    if isinstance(policy, str):
        return ExternalPolicy(
            _imported(policy),
            name or policy.partition(":")[2],
            function_identity(policy),
            policy,
            port_version,
        )
    if isinstance(policy, TrainedPolicy):
        default = f"{policy.origin.get('run', 'policy')}-g{policy.origin.get('generation', 0)}"
        port = policy.port_version if port_version is None else port_version
        return ExternalPolicy(
            policy, name or default, f"sha256:{policy.content_hash}", "TrainedPolicy", port
        )
    if name is None:
        raise ValueError("name= is needed for a policy given as a Python object: the row's label")
    return ExternalPolicy(
        policy, name, f"name:{name}", f"python:{type(policy).__qualname__}", port_version
    )


def _imported(policy: str) -> Any:
    """The function ``module:function`` names, imported from the current directory as ``python
    -m`` would; a ValueError in one line for a module that does not import or no callable."""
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
    except Exception as error:  # noqa: BLE001 — the module's own code failed as it loaded
        raise ValueError(
            f"cannot load the policy {policy!r}: importing {module} raised "
            f"{type(error).__name__}: {error}"
        ) from error
    if getattr(target, "act", None) is None and not callable(target):
        raise ValueError(
            f"the policy {policy!r} is not callable ({type(target).__name__}): give a function "
            "observation -> action, or an object with act"
        )
    return target


MEMORY = "sqlite://"
"""Where ``db=None`` scores: a database in memory, gone with the call (nothing stored)."""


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
    created if missing, or a Client opened with ``write=True``) as external run ``NAME-sSEED``;
    with ``db=None``, score it and store nothing (no file is made; the protocol is then a
    built-in name or an ``EvaluationProtocol``).

    ``policy``: a ``TrainedPolicy``, a ``.npz`` policy file, ``"module:function"``, or any
    object with ``act(observation) -> action`` (or callable so), optionally ``reset(rng)``.
    Calling it again adds only missing episodes; several ``seed`` values give several runs of
    one external model (one Table 1 row, n = the number of seeds). ``port_version``: the port
    it plays on (default: a policy file's own, else the latest); one policy on two ports is two
    models. A policy that raises or returns NaN in its first episodes stores nothing and leaves
    no new file (``external.PolicyError``).
    """
    resolved = resolve_policy(policy, name, port_version)  # before any database is touched
    if isinstance(db, Client):
        if not db.writable:
            raise ValueError("evaluate_policy stores episodes: open the database with write=True")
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
        if path is not None and not path.exists():  # made once the first episodes have played
            store = lambda: opened.enter_context(RunStore(url, create=True))  # noqa: E731
        else:
            store = opened.enter_context(RunStore(url, create=True))
        return score_policy(store, resolved, protocol, seed=seed, progress=progress)


def score_policy(
    store: RunStore | Callable[[], RunStore],
    policy: ExternalPolicy,
    protocol: str | EvaluationProtocol,
    *,
    seed: int = 0,
    progress: Progress | None = None,
) -> ExternalScore:
    """``evaluate_policy`` and ``antmorph evaluate --policy`` on a resolved policy: ``store``
    is the database, or the function that creates it once there is something to store
    (:func:`antmorph.evolution.evaluation.score_external`)."""
    existing = store if isinstance(store, RunStore) else None
    chosen = protocol if isinstance(protocol, EvaluationProtocol) else None
    chosen = chosen or resolve_protocol(existing, protocol)
    opened: list[RunStore] = []

    def created() -> RunStore:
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
