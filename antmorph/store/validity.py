"""What every reader relies on beyond the checksums: JSON that parses, a run config that
describes a network, and blobs whose shapes fit it.

The store sits below the pipeline and does not know what a config means: the caller passes
``network_of(config, seed)``, the network a run's config and seed give (``antmorph db check``
passes :func:`antmorph.evolution.checkpoints.initial_network`). Without it the JSON is checked,
not the configs or the shapes.

A checksum says the bytes are those that were written; it cannot say they were right. A config
edited by hand into invalid JSON, or an empty fitness blob written with its own CRC, passes it,
and then every reader fails without naming the run. ``antmorph db check``
(:meth:`antmorph.store.RunStore.check`) runs :func:`json_problems` and :func:`run_problems`;
readers raise :class:`~antmorph.store.errors.DamagedRecordError` naming the run where they meet
such data.

The shapes, from the run's config and its merges: every fitness vector holds ``popsize``
values; every checkpoint is an optimizer state (OpenES's, CMA-ES's or another registered
format's: :mod:`antmorph.state_formats`) of as many parameters as the network had then (the
weights of a static network; rules in force × rule width otherwise); every rule assignment has
one rule index per connection, each below the rules of its version; every merge's tables are
(rules before × width) and (rules after × width), its cluster sizes one per new rule, summing to
the rules before. A run whose config is not antmorph's (no ``model``: stored through the store's
API) has its JSON checked, not its shapes. Fitness and checkpoint blobs are measured in the
database (``length``, a header prefix), never loaded whole.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
import sqlalchemy as sa
from sqlalchemy.orm import Session

from antmorph.state_formats import format_of, longest_header
from antmorph.store import arrays, integrity
from antmorph.store.models import (
    CheckpointRow,
    GenerationRow,
    MergeEventRow,
    RuleAssignmentRow,
    RunRow,
    RunSessionRow,
)
from antmorph.store.provenance import config_hash

if TYPE_CHECKING:
    from antmorph.store.models import AnyRow

JSON_COLUMNS: dict[str, tuple[str, ...]] = {
    "runs": ("config", "provenance"),
    "run_sessions": ("provenance",),
    "evaluation_protocols": ("definition",),
    "studies": ("settings", "throughput"),
    "study_tasks": ("spec",),
}
"""Every JSON column, by table (each table's key is ``id``). Each holds a JSON object
(:class:`antmorph.store.models.JSONObject`); ``studies.throughput`` may be NULL too."""

OPTIONAL_JSON = {("studies", "throughput")}

RUN_COLUMNS = (
    RunRow.id,
    RunRow.name,
    RunRow.seed,
    RunRow.status,
    sa.type_coerce(RunRow.config, sa.Text).label("config"),
    RunRow.config_hash,
    RunRow.parent_run_id,
    RunRow.branched_from_merge_id,
)
"""What :func:`run_problems` reads of each run: the config as stored, parsed here."""


def json_problems(session: Session, location: str, names: dict[int, str]) -> Iterator[str]:
    """Every stored JSON value that does not parse, or is not the object its column holds, one
    line each. The text is read as stored (SQLite keeps JSON as text; a PostgreSQL json column
    cannot hold anything but JSON, which its driver parses)."""
    connection = session.connection()
    parsed = connection.dialect.name != "sqlite"
    tables = set(sa.inspect(connection).get_table_names())
    for table, columns in JSON_COLUMNS.items():
        if table not in tables:
            continue
        listed = ", ".join(columns)
        for row in connection.exec_driver_sql(f"SELECT id, {listed} FROM {table} ORDER BY id"):
            for column, value in zip(columns, row[1:]):
                reason = None if parsed else json_reason(value)
                what = "not valid JSON"
                if reason is None:
                    value = value if parsed or value is None else json.loads(value)
                    optional = (table, column) in OPTIONAL_JSON and value is None
                    reason = None if optional else integrity.object_problem(value)
                    what = "not a JSON object"
                if reason is None:
                    continue
                where = (
                    f"run {row[0]} ({names.get(row[0])})"
                    if table == "runs"
                    else f"table {table} row {row[0]}"
                )
                yield f"{location}: {where}: stored {column} is {what} ({reason})"


def json_reason(value: Any) -> str | None:
    """Why a stored JSON text does not parse; ``None`` when it does (or was parsed already)."""
    if not isinstance(value, (str, bytes)):
        return None
    try:
        json.loads(value)
    except ValueError as error:
        return str(error)
    return None


class NetworkShape(Protocol):
    """What the shapes are measured by: a network (a PolicySpec), read-only."""

    @property
    def kind(self) -> str: ...
    @property
    def n_rules(self) -> int | None: ...
    @property
    def n_connections(self) -> int: ...
    @property
    def rule_width(self) -> int | None: ...


NetworkOf = Callable[[dict[str, Any], int], NetworkShape]
"""``network_of(config, seed)``: the network (a PolicySpec) of a stored config and seed; raises
ValueError or TypeError for a config that is not a valid one."""


def run_problems(
    session: Session, location: str, run: AnyRow, network_of: NetworkOf | None = None
) -> Iterator[str]:
    """Everything about one run's config, history and blobs that readers would trip on."""
    config = run.config
    if isinstance(config, (str, bytes)):  # SQLite's text; PostgreSQL's driver parses json
        if json_reason(config) is not None:
            return  # json_problems has said why
        config = json.loads(config)
    if not isinstance(config, dict):
        return  # json_problems has said what it holds
    if config_hash(config) != run.config_hash:
        yield (
            f"damaged data in {location}: runs.config of run {run.name!r} (id {run.id}) does "
            f"not match its config_hash {run.config_hash[:12]}…: the config was changed after "
            "the run was made (its hash is what runs with the same config are found by)"
        )
    if "model" not in config or network_of is None:  # a config of its own, or no reader
        return
    try:
        spec = network_of(config, run.seed)
    except (TypeError, ValueError) as error:
        yield (
            f"{location}: run {run.id} ({run.name}): stored config is not a valid RunConfig "
            f"({error})"
        )
        return
    shapes = _Shapes(session, location, run, spec)
    yield from shapes.history(int(config["generations"]))
    yield from shapes.fitness(int(config["popsize"]), config.get("episode_steps"))
    yield from shapes.checkpoints()
    yield from shapes.assignments()
    yield from shapes.merges()


class _Shapes:
    """The expected shapes of one run's blobs, and the rows that do not have them."""

    def __init__(self, session: Session, location: str, run: AnyRow, spec: NetworkShape) -> None:
        self.session, self.location, self.run, self.spec = session, location, run, spec
        self.events = session.execute(
            sa.select(
                MergeEventRow.generation, MergeEventRow.rules_before, MergeEventRow.rules_after
            )
            .where(MergeEventRow.run_id == run.id)
            .order_by(MergeEventRow.generation)
        ).all()
        self.start_rules: int | None = spec.n_rules
        if run.branched_from_merge_id is not None:
            parent = session.get(MergeEventRow, run.branched_from_merge_id)
            self.start_rules = None if parent is None else parent.rules_after

    def problem(self, table: str, column: str, where: str, what: str) -> str:
        return (
            f"damaged data in {self.location}: {table}.{column} of run {self.run.name!r} "
            f"(id {self.run.id}), {where}, {what}"
        )

    def rules_at(self, generation: int) -> int | None:
        """Rules in force after ``generation`` (its merge included)."""
        rules = self.start_rules
        for event in self.events:
            if event.generation <= generation:
                rules = event.rules_after
        return rules

    def parameters_at(self, generation: int) -> int | None:
        if self.spec.kind == "static":
            return self.spec.n_connections
        rules, width = self.rules_at(generation), self.spec.rule_width
        assert width is not None  # a network with rules: each rule has a width
        return None if rules is None else rules * width

    def first_generation(self) -> int:
        """The first generation the run computed: its first session's (a branch begins after
        its parent's generation), or for a store that keeps no sessions its branch point's."""
        first = self.session.scalars(
            sa.select(RunSessionRow.generation)
            .where(RunSessionRow.run_id == self.run.id)
            .order_by(RunSessionRow.id)
            .limit(1)
        ).first()
        if first is not None:
            return int(first)
        if self.run.branched_from_merge_id is not None:
            parent = self.session.get(MergeEventRow, self.run.branched_from_merge_id)
            return 0 if parent is None else parent.generation + 1
        return 0

    def history(self, generations: int) -> Iterator[str]:
        """One generation row for each generation from the run's first to its last, and its
        latest state (the last checkpoint) that of its last generation: a row deleted in the
        middle leaves every curve with a hole; a deleted last checkpoint sends a resume back to
        the one before, deleting the generations after it; a FINISHED run has them all."""
        stored = self.session.scalars(
            sa.select(GenerationRow.generation)
            .where(GenerationRow.run_id == self.run.id)
            .order_by(GenerationRow.generation)
        ).all()
        kept = self.session.scalars(
            sa.select(CheckpointRow.generation)
            .where(CheckpointRow.run_id == self.run.id)
            .order_by(CheckpointRow.generation)
        ).all()
        first, rows = self.first_generation(), set(stored)
        where = f"generations of run {self.run.name!r} (id {self.run.id})"
        if stored:
            last = stored[-1]
            missing = [g for g in range(first, last + 1) if g not in rows]
            if missing:
                yield (
                    f"damaged data in {self.location}: {where}: {_generations(missing)} "
                    f"{'is' if len(missing) == 1 else 'are'} missing between generation {first} "
                    f"and generation {last}"
                )
            latest = kept[-1] if kept else None
            if latest is None or latest < last:
                back = (
                    "none is kept, so a resume would start the run again"
                    if latest is None
                    else f"a resume would go back to generation {latest}'s"
                )
                yield (
                    f"damaged data in {self.location}: checkpoints of run {self.run.name!r} "
                    f"(id {self.run.id}): the last generation, {last}, has no checkpoint: the "
                    f"run's latest state is gone ({back} and delete the generations after it)"
                )
        orphans = [g for g in kept if g not in rows and g != first - 1]  # a branch's start
        if orphans:
            yield (
                f"damaged data in {self.location}: checkpoints of run {self.run.name!r} (id "
                f"{self.run.id}): the checkpoint of {_generations(orphans)} has no generation row"
            )
        if self.run.status == "FINISHED" and (not stored or stored[-1] != generations - 1):
            done = "none is stored" if not stored else f"the last stored is {stored[-1]}"
            yield (
                f"damaged data in {self.location}: {where}: the run is FINISHED, but {done}, "
                f"not the last of its config's {generations} generations ({generations - 1})"
            )

    def fitness(self, popsize: int, episode_steps: int | None) -> Iterator[str]:
        """Each fitness vector holds ``popsize`` values, and the generation's env steps are
        what ``popsize`` episodes can take: one step each at least, ``episode_steps`` at most
        (the store keeps the total, not each episode's)."""
        query = (
            sa.select(
                GenerationRow.generation,
                sa.func.length(GenerationRow.fitness),
                GenerationRow.env_steps,
            )
            .where(GenerationRow.run_id == self.run.id)
            .order_by(GenerationRow.generation)
        )
        most = None if episode_steps is None else popsize * int(episode_steps)
        for generation, size, steps in self.session.execute(query):
            if size != 8 * popsize:
                yield self.problem(
                    "generations",
                    "fitness",
                    f"generation {generation}",
                    f"holds {size / 8:g} fitness values, not the config's popsize {popsize}",
                )
            if steps < popsize or (most is not None and steps > most):
                bound = (
                    f"fewer than one step for each of {popsize} episodes"
                    if steps < popsize
                    else f"more than {popsize} episodes of at most {episode_steps} steps take"
                )
                yield self.problem(
                    "generations", "env_steps", f"generation {generation}", f"is {steps}, {bound}"
                )

    def checkpoints(self) -> Iterator[str]:
        """Each checkpoint is an optimizer state of the network's size then, with no NaN or
        ±inf where a resume would continue from it. One state in memory at a time."""
        keys = self.session.execute(
            sa.select(CheckpointRow.id, CheckpointRow.generation)
            .where(CheckpointRow.run_id == self.run.id)
            .order_by(CheckpointRow.generation)
        ).all()
        for key, generation in keys:
            blob = sa.select(CheckpointRow.state).where(CheckpointRow.id == key)
            state = bytes(self.session.scalar(blob) or b"")
            head = state[: longest_header()]
            what = self._state_problem(generation, len(state), head) or _nonfinite_state(state)
            if what is not None:
                yield self.problem("checkpoints", "state", f"generation {generation}", what)

    def _state_problem(self, generation: int, size: int, head: bytes) -> str | None:
        found = format_of(head)
        if found is None or len(head) < found.header.size:
            return f"is not an optimizer state ({size} bytes)"
        fields = found.header.unpack_from(head)
        n, expected_size = fields[2], found.size(fields)
        if size != expected_size:
            return (
                f"is {found.words} of {size} bytes, where its header ({n} parameters) says "
                f"{expected_size}"
            )
        expected = self.parameters_at(generation)
        if expected is not None and n != expected:
            return f"holds {n} parameters; the network then had {expected}"
        return None

    def assignments(self) -> Iterator[str]:
        made_by = {event.generation: event.rules_after for event in self.events}
        keys = self.session.execute(
            sa.select(RuleAssignmentRow.id, RuleAssignmentRow.version, RuleAssignmentRow.generation)
            .where(RuleAssignmentRow.run_id == self.run.id)
            .order_by(RuleAssignmentRow.version)
        ).all()
        for key, version, generation in keys:
            blob = self.session.scalar(
                sa.select(RuleAssignmentRow.rule_index).where(RuleAssignmentRow.id == key)
            )
            assert blob is not None  # the row just read by its id
            rules = self.start_rules if generation is None else made_by.get(generation)
            where = f"assignment version {version} " + (
                "(run start)" if generation is None else f"(generation {generation})"
            )
            what = _assignment_problem(blob, self.spec.n_connections, rules)
            if what is not None:
                yield self.problem("rule_assignments", "rule_index", where, what)

    def merges(self) -> Iterator[str]:
        width = self.spec.rule_width
        for event in self.events:
            row = self.session.execute(
                sa.select(
                    MergeEventRow.cluster_sizes,
                    MergeEventRow.rule_table_before,
                    MergeEventRow.rule_table_after,
                ).where(
                    MergeEventRow.run_id == self.run.id,
                    MergeEventRow.generation == event.generation,
                )
            ).one()
            expected = {
                "rule_table_before": (event.rules_before, width),
                "rule_table_after": (event.rules_after, width),
                "cluster_sizes": (event.rules_after,),
            }
            for column, shape in expected.items():
                what = _array_problem(getattr(row, column), shape)
                if what is None and column == "cluster_sizes":
                    total = int(arrays.decode_indices(row.cluster_sizes).sum())
                    if total != event.rules_before:
                        what = f"sums to {total}, not the {event.rules_before} rules merged"
                if what is not None:
                    yield self.problem(
                        "merge_events", column, f"generation {event.generation}", what
                    )


def _nonfinite_state(state: bytes) -> str | None:
    """Where an optimizer state (of a size that fits its header) holds NaN or ±inf in what a
    resume continues from, as its format says: OpenES's σ, lr, mean and Adam's moments;
    CMA-ES's σ and mean."""
    found = format_of(state)
    assert found is not None  # _state_problem has said so otherwise
    parts = found.resumed(state, found.header.unpack_from(state))
    bad = [name for name, value in parts.items() if not np.isfinite(value).all()]
    if not bad:
        return None
    return f"holds NaN or ±inf in its {', '.join(bad)}: a resume would continue from it"


def _generations(generations: list[int]) -> str:
    """'generation 3', 'generations 3, 4 and 7', 'generations 3, 4, … and 12 more'."""
    if len(generations) == 1:
        return f"generation {generations[0]}"
    if len(generations) > 10:
        shown = ", ".join(str(g) for g in generations[:8])
        return f"generations {shown}, … and {len(generations) - 8} more"
    return f"generations {', '.join(str(g) for g in generations[:-1])} and {generations[-1]}"


def _decoded(blob: bytes) -> np.ndarray | str:
    try:
        return arrays.decode_array(blob)
    except (ValueError, TypeError, EOFError) as error:
        return f"is not an npy array ({error})"


def _array_problem(blob: bytes, shape: tuple[int, ...]) -> str | None:
    array = _decoded(blob)
    if isinstance(array, str):
        return array
    if array.shape != shape:
        return f"has shape {array.shape}, not {shape}"
    return None


def _assignment_problem(blob: bytes, connections: int, rules: int | None) -> str | None:
    array = _decoded(blob)
    if isinstance(array, str):
        return array
    if array.shape != (connections,):
        return f"has shape {array.shape}, not one rule per connection ({connections},)"
    if array.dtype.kind not in "iu":
        return f"holds {array.dtype} values, not rule indices"
    if rules is not None and array.size and int(array.max()) >= rules:
        return f"names rule {int(array.max())}; the run then had {rules} rules"
    return None


def fitness_problem(sizes: list[int]) -> int | None:
    """The index of the first fitness blob whose length differs from the first's (or is not a
    whole number of float64), ``None`` when they can be read as one array."""
    for index, size in enumerate(sizes):
        if size % 8 or size != sizes[0]:
            return index
    return None
