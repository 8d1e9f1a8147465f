"""The evaluation repository: named evaluation protocols, and the batches of episodes stored
by ``antmorph evaluate``.

:class:`EvaluationRepository` adds to :class:`~antmorph.store.runs.RunRepository`:

- :meth:`~EvaluationRepository.define_protocol` (a name, once stored, means one definition for
  the life of the database) and :meth:`~EvaluationRepository.protocols`;
- :meth:`~EvaluationRepository.record_evaluation` (a batch, or one more chunk of it, each in
  its own transaction, so an evaluation stopped halfway keeps what it finished; an episode
  already stored for the same ES mean, episode length, body, task and index is not stored
  twice) and :meth:`~EvaluationRepository.evaluated` (what is stored already);
- :meth:`~EvaluationRepository.protocols_scored` (the protocols some runs were scored under);
- :meth:`~EvaluationRepository.evaluations` (every batch of a run, episodes in recorded order,
  NaN where SQLite stored NULL).
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable, Sequence
from typing import TYPE_CHECKING, Any

import sqlalchemy as sa

from antmorph.store.errors import StoreError
from antmorph.store.models import (
    EvaluationBatchRow,
    EvaluationProtocolRow,
    EvaluationRow,
    RunRow,
)
from antmorph.store.records import (
    EpisodeKey,
    EvaluationBatch,
    EvaluationEpisode,
    StoredProtocol,
)
from antmorph.store.runs import RunRepository

if TYPE_CHECKING:
    from antmorph.store.models import AnyRow


class EvaluationRepository(RunRepository):
    """The evaluation protocols and evaluations of one database's runs (module docstring)."""

    def define_protocol(self, name: str, definition: dict[str, Any]) -> None:
        """Keep an evaluation protocol under ``name``; a name, once stored, is one definition.

        Raises :class:`StoreError` when ``name`` already means another definition.
        """
        with self.db.transaction() as session:
            stored = EvaluationProtocolRow.find_by_name(session, name)
            if stored is None:
                session.add(
                    EvaluationProtocolRow(name=name, definition=definition, created_at=time.time())
                )
            elif stored.definition != definition:
                raise StoreError(
                    f"evaluation protocol {name!r} in {self.location} is defined otherwise "
                    f"({_describe_protocol(stored.definition)}); choose another name"
                )

    def protocols(self) -> list[StoredProtocol]:
        """Every evaluation protocol this database has used, in the order they were defined."""
        with self.db.transaction(write=False) as session:
            rows = session.scalars(
                sa.select(EvaluationProtocolRow).order_by(EvaluationProtocolRow.id)
            )
            return [StoredProtocol(r.name, r.definition, r.created_at) for r in rows]

    def protocols_scored(self, run_ids: Iterable[int]) -> set[str]:
        """The protocols these runs' evaluations were stored under: one query over the batches,
        no episode read (what `report` names when it counts no run under its own)."""
        query = (
            sa.select(EvaluationProtocolRow.name)
            .join(EvaluationBatchRow, EvaluationProtocolRow.id == EvaluationBatchRow.protocol_id)
            .where(EvaluationBatchRow.run_id.in_(list(run_ids)))
            .distinct()
        )
        with self.db.transaction(write=False) as session:
            return set(session.scalars(query))

    def evaluated(self, run_id: int, generation: int, max_steps: int) -> set[EpisodeKey]:
        """(body, task, episode) already stored for this ES mean and episode length
        (``EvaluationEpisode.key``)."""
        with self.db.transaction(write=False) as session:
            return EvaluationRow.keys_of(session, run_id, int(generation), int(max_steps))

    def record_evaluation(
        self,
        run_id: int,
        generation: int,
        episodes: Sequence[EvaluationEpisode],
        *,
        max_steps: int | None = None,
        protocol: str | None = None,
        batch_id: int | None = None,
    ) -> int:
        """Store evaluation episodes of the ES mean of ``generation``; returns the batch id.

        The first call of an `evaluate` opens a batch; later chunks pass its ``batch_id`` and
        are added to it, each in its own transaction, so an evaluation stopped halfway keeps
        what it finished. With ``max_steps``, an episode already stored for the same ES mean,
        episode length, body, task and index (by any batch) is not stored twice.
        """
        with self.db.transaction() as session:
            RunRow.find_or_raise(session, run_id, self.location)
            if batch_id is None:
                protocol_row = (
                    None
                    if protocol is None
                    else EvaluationProtocolRow.find_by_name(session, protocol)
                )
                if protocol is not None and protocol_row is None:
                    raise StoreError(f"no evaluation protocol {protocol!r} in {self.location}")
                batch = EvaluationBatchRow(
                    run_id=run_id,
                    generation=int(generation),
                    recorded_at=time.time(),
                    protocol_id=None if protocol_row is None else protocol_row.id,
                    max_steps=None if max_steps is None else int(max_steps),
                )
                session.add(batch)
                session.flush()
                batch_id = batch.id
            done: set[EpisodeKey] = set()
            if max_steps is not None:
                done = EvaluationRow.keys_of(session, run_id, int(generation), int(max_steps))
            rows = [_evaluation_row(batch_id, e) for e in episodes if e.key not in done]
            if rows:
                session.execute(sa.insert(EvaluationRow), rows)
            return batch_id

    def evaluations(self, run_id: int) -> list[EvaluationBatch]:
        """Every evaluation of a run, batch by batch, episodes in recorded order."""
        with self.db.transaction(write=False) as session:
            RunRow.find_or_raise(session, run_id, self.location)
            batches = session.execute(
                sa.select(EvaluationBatchRow, EvaluationProtocolRow.name)
                .outerjoin(
                    EvaluationProtocolRow,
                    EvaluationProtocolRow.id == EvaluationBatchRow.protocol_id,
                )
                .where(EvaluationBatchRow.run_id == run_id)
                .order_by(EvaluationBatchRow.id)
            ).all()
            rows = EvaluationRow.of_run(session, run_id)
        episodes: dict[int, list[EvaluationEpisode]] = {batch.id: [] for batch, _ in batches}
        for row in rows:
            episodes[row.batch_id].append(_evaluation_episode(row))
        return [
            EvaluationBatch(
                batch.id,
                run_id,
                batch.generation,
                batch.recorded_at,
                tuple(episodes[batch.id]),
                protocol=protocol,
                max_steps=batch.max_steps,
            )
            for batch, protocol in batches
        ]


_REWARD_TERMS = ("score", "alive", "progress", "electricity", "joints_at_limit", "feet_collision")


def _evaluation_row(batch_id: int, episode: EvaluationEpisode) -> dict[str, Any]:
    fl, fr, bl, br = episode.ankles
    return {
        "batch_id": batch_id,
        "morphology": episode.morphology,
        "episode": episode.episode,
        "ankle_fl": fl,
        "ankle_fr": fr,
        "ankle_bl": bl,
        "ankle_br": br,
        **{term: float(getattr(episode, term)) for term in _REWARD_TERMS},
        "steps": int(episode.steps),
        "task": episode.task,
        "body_parameters": episode.body_parameters,
    }


def _describe_protocol(definition: dict[str, Any]) -> str:
    from antmorph.text import plural

    counts = (
        (len(definition.get("bodies", ())), "body"),
        (definition.get("episodes"), "episode"),
        (definition.get("max_steps"), "step"),
    )
    return " × ".join(
        plural(n, noun) if isinstance(n, int) else f"{n} {noun}s" for n, noun in counts
    )


def _evaluation_episode(row: AnyRow) -> EvaluationEpisode:
    return EvaluationEpisode(
        morphology=row.morphology,
        ankles=(row.ankle_fl, row.ankle_fr, row.ankle_bl, row.ankle_br),
        episode=row.episode,
        **{
            term: math.nan if getattr(row, term) is None else getattr(row, term)
            for term in _REWARD_TERMS
        },
        steps=row.steps,
        task=row.task,
        body_parameters=row.body_parameters,
    )
