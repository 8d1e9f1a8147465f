"""`antmorph study show`: where a study stands, in one screen.

A study of 25 tasks once took ~60 lines at 80 columns: every task in a boxed table, the DONE
ones with the rest. The listing is now the study's counts (by state, and done by kind), then
the tasks that need an eye: RUNNING (and STALE: held by a process that died), FAILED, and the
PENDING ones next in line, as many as a 24-line screen holds, with a line saying how many more
and how to see them (``--all``: every task; ``--state S``: those in a state). Below 120
columns in aligned columns (antmorph.cli.columns), the boxed table from there.
"""

from __future__ import annotations

import json
from typing import TYPE_CHECKING

import click
from rich.console import Console, RenderableType
from rich.table import Table
from rich.text import Text

from antmorph.cli import columns
from antmorph.cli.columns import NARROW
from antmorph.cli.options import open_store
from antmorph.cli.watch import refuse_interval, watch
from antmorph.report.tables import IDENTIFIER
from antmorph.text import plural, printable

if TYPE_CHECKING:
    from antmorph.store.records import RunSummary
    from antmorph.store.studies import StudyInfo

TASK_STATES = ("PENDING", "RUNNING", "STALE", "DONE", "FAILED")
"""What `--state` takes: a task's stored state, or STALE (RUNNING, its holder dead)."""
SCREEN = 24
"""The lines a listing of `study show` fits in without --all (a terminal's first screen)."""
HEAD = 5  # the title, the counts by state and by kind, the header, the "more" line
KINDS = (("run", "runs"), ("branch", "branches"), ("evaluate", "evaluations"), ("report", "report"))
STYLES = {"RUNNING": "green", "STALE": "bold red", "FAILED": "red", "DONE": "dim"}
TASK_COLUMNS = (
    columns.Column("task"),
    columns.Column("state"),
    columns.Column("progress", keep=3),
    columns.Column("run", keep=2),
    columns.Column("holder", keep=1),
)


def show_study(name, db, states, show_all, as_json, watching, interval) -> None:
    """The `study show` command: JSON, the listing once, or the listing watched."""
    wanted = {state.upper() for state in states}
    refuse_interval(interval, watching)
    if watching:
        if as_json:
            raise click.UsageError(
                "--watch redraws the listing for a person; --json prints it once"
            )
        watch(
            lambda width, height: _view(*_read(name, db), wanted, show_all, width, height), interval
        )
        return
    info, runs = _read(name, db)
    screen = None if wanted or show_all else SCREEN  # what was asked for is listed whole
    if as_json:
        tasks = [task for task in _tasks(info, runs) if not wanted or _state(task) in wanted]
        data = {"study": name, "settings": info.settings, "counts": info.counts(), "tasks": tasks}
        click.echo(json.dumps(data, indent=1))
        return
    console = Console(highlight=False)
    for part in _view(info, runs, wanted, show_all, console.width, screen):
        console.print(part, soft_wrap=isinstance(part, Text), crop=not isinstance(part, Text))


def _read(name: str, db: str | None) -> tuple[StudyInfo, dict[str, RunSummary]]:
    """The study and the database's runs by name: one reading."""
    from antmorph.store.studies import StudyStore

    with open_store(db) as store, StudyStore(store.url) as studies:
        info = studies.get(name)
        runs = {s.run.name: s for s in store.list_runs()}
    return info, runs


def _tasks(info, runs) -> list[dict]:
    from antmorph.study.specs import task_json

    return [task_json(task, runs) for task in info.tasks]


def _state(task: dict) -> str:
    return "STALE" if task["stale"] else task["state"]


def _view(info, runs, wanted, show_all, width: int, height: int | None) -> list[RenderableType]:
    """The listing at ``width`` columns in at most ``height`` lines (None: no limit)."""
    tasks = _tasks(info, runs)
    boxes = 0 if width < NARROW else 4  # the boxed table's rules above, below and in its head
    failures = sum(bool(task.error) and task.state == "FAILED" for task in info.tasks)
    room = None if height is None else height - HEAD - boxes - failures
    shown, more = _chosen(tasks, wanted, show_all, room)
    parts: list[RenderableType] = [Text(printable(_title(info))), Text(_by_state(info))]
    parts.append(Text(_by_kind(info)))
    rows = [_row(task, compact=width < NARROW) for task in shown]
    if not rows:
        parts.append(Text(printable(_nothing_listed(info, wanted))))
    elif width < NARROW:
        fitted = columns.fit(TASK_COLUMNS, rows, width)
        parts += columns.lines(TASK_COLUMNS, rows, fitted)
    else:
        parts.append(_table(rows))
    if more:
        parts.append(Text(more))
    parts += [Text(printable(line), style="red") for line in _failures(info, shown)]
    return parts


def _nothing_listed(info, wanted) -> str:
    if wanted:
        return f"no task is {' or '.join(sorted(wanted))}"
    report = info.settings.get("report_dir")
    return "every task is done" + (f"; its report is in {report}" if report else "")


def _chosen(tasks, wanted, show_all, room: int | None) -> tuple[list[dict], str]:
    """The tasks to list, and the line that says what is left out (empty where nothing is):
    every task with --all, those in ``wanted`` with --state, else the RUNNING, STALE and
    FAILED ones and the first PENDING ones, in the study's order, within ``room`` lines."""
    if show_all or wanted:
        chosen = [t for t in tasks if show_all or _state(t) in wanted]
        return _within(chosen, room)
    urgent = [t for t in tasks if _state(t) in ("RUNNING", "STALE", "FAILED")]
    pending = [t for t in tasks if _state(t) == "PENDING"]
    space = len(pending) if room is None else max(0, room - len(urgent))
    keys = {t["key"] for t in urgent + pending[:space]}
    chosen = [t for t in tasks if t["key"] in keys]
    left = len(pending) - min(space, len(pending))
    done = sum(_state(t) == "DONE" for t in tasks)
    unlisted = [f"{left} more PENDING"] * bool(left) + [f"{done} DONE"] * bool(done)
    if not unlisted:
        return chosen, ""
    return (
        chosen,
        f"(not listed: {', '.join(unlisted)}; --all or --state S lists them)",
    )


def _within(chosen: list[dict], room: int | None) -> tuple[list[dict], str]:
    if room is None or len(chosen) <= room:
        return chosen, ""
    return chosen[
        : max(1, room)
    ], f"(… {len(chosen) - max(1, room)} more: a taller terminal shows them)"


def _title(info) -> str:
    settings = info.settings
    return (
        f"study {info.name} ({settings['scale']} scale, protocol {settings['protocol']}): "
        f"{plural(len(info.tasks), 'task')}"
    )


def _by_state(info) -> str:
    """``28 PENDING, 1 RUNNING, 1 DONE, 1 FAILED`` (and how many of the RUNNING are stale)."""
    counts = ", ".join(f"{n} {state}" for state, n in info.counts().items() if n)
    stale = sum(task.stale for task in info.tasks)
    return counts + (f" ({stale} STALE: its process died)" if stale else "")


def _by_kind(info) -> str:
    """Done of each kind of task: ``runs 4/10, branches 0/5, evaluations 0/15, report 0/1``."""
    parts = []
    for kind, label in KINDS:
        of_kind = [t for t in info.tasks if t.kind == kind]
        if of_kind:
            done = sum(t.state == "DONE" for t in of_kind)
            parts.append(f"{label} {done}/{len(of_kind)}")
    return "done: " + ", ".join(parts)


def _row(task: dict, *, compact: bool) -> tuple:
    state = _state(task)
    progress = task["progress"]
    if compact:  # 12/80 generations → 12/80 gens
        progress = progress.replace(" generations", " gens")
    cells = (task["key"], state, progress, task["run"] or "-", task["holder"] or "-")
    printed: list[str | Text] = [printable(cell) for cell in cells]
    printed[1] = Text(state, style=STYLES.get(state, ""))
    return tuple(printed)


def _table(rows) -> Table:
    table = Table()
    for column in TASK_COLUMNS:
        table.add_column(column.header, **IDENTIFIER if column.header in ("task", "run") else {})
    for row in rows:
        table.add_row(*(cell if isinstance(cell, Text) else Text(cell) for cell in row))
    return table


def _failures(info, shown) -> list[str]:
    """The first line of each listed FAILED task's error."""
    keys = {task["key"] for task in shown}
    return [
        f"{task.key} failed: {task.error.splitlines()[0]}"
        for task in info.tasks
        if task.error and task.key in keys
    ]
