"""Commands that manage runs: rm, rename, tag, note.

A run is named by its id (digits) or its name (never all digits). Each command is one
transaction: it happens completely or not at all, and no other run changes. With --json each
prints what it did as one JSON value, for scripts (the same exit status).
"""

from __future__ import annotations

import click

from antmorph.cli.options import db_option, echo_json, json_option, open_store
from antmorph.text import plural, printable
from antmorph.text import run_ref as ref_of


@click.command()
@click.argument("run_refs", metavar="RUN...", nargs=-1, required=True)
@db_option
@click.option("--yes", "-y", is_flag=True, help="Do not ask before deleting branches too.")
@json_option('The deleted runs as one JSON array: [{"id", "name"}].')
def rm(run_refs, db, yes, as_json):
    """Delete runs and everything stored for them (generations, checkpoints, merges, evaluations).

    A running run is refused (its process is alive on this host, or on another host its
    heartbeat is fresh): stop it first. A run's branches start from its merge events and their
    history lives in it, so they go with it: antmorph lists them and asks first (--yes skips the
    question), and deletes exactly the runs it named.
    """
    with open_store(db) as store:
        with store.reading():
            runs = [store.get_run(ref_of(ref), readable=False) for ref in run_refs]  # damaged too
            named = {run.id for run in runs}
            branches = {
                branch.id: branch
                for run in runs
                for branch in store.branches(run.id)
                if branch.id not in named
            }
        confirmed = None
        if branches and not yes:
            listed = ", ".join(f"{b.id} {b.name!r}" for b in branches.values())  # repr: escaped
            if not _confirm(
                f"{plural(len(branches), 'branch')} of these runs will be deleted too: {listed}. "
                "Delete?"
            ):
                raise click.ClickException("nothing deleted (not confirmed; --yes does not ask)")
            confirmed = named | set(branches)
        deleted = store.delete_runs([run.id for run in runs], confirmed=confirmed)
    if as_json:
        echo_json([{"id": run.id, "name": run.name} for run in deleted])
        return
    for run in deleted:
        click.echo(f"deleted run {run.id} ({printable(run.name)})")


def _labels(run) -> dict:
    """A run's id, name, tags and note: what rename, tag and note print with --json."""
    return {"id": run.id, "name": run.name, "tags": list(run.tags), "note": run.note}


def _confirm(question: str) -> bool:
    """Whether the user answers yes (no answer, or end of input, is no). Unlike click.confirm,
    Ctrl-C at the question stays Ctrl-C: one ``interrupted:`` line and status 130, as anywhere."""
    click.echo(f"{question} [y/N]: ", nl=False, err=True)
    try:
        answer = input()
    except EOFError:
        answer = ""
    return answer.strip().lower() in ("y", "yes")


@click.command()
@click.argument("run_ref", metavar="RUN")
@click.argument("new_name", metavar="NEW_NAME")
@db_option
@json_option('One JSON object: {"id", "old_name", "name", "tags", "note"}.')
def rename(run_ref, new_name, db, as_json):
    """Give RUN a new name (unique; not all digits, which would read as an id). A running run
    can be renamed: its process names it by id, and its last line gives the new name. A run of
    a study keeps the name the study's plan gives it (the study finds it by that name)."""
    with open_store(db) as store:
        old = store.get_run(ref_of(run_ref))
        run = store.rename_run(old.id, new_name)
    if as_json:
        echo_json({"id": run.id, "old_name": old.name, **_labels(run)})
        return
    click.echo(f"run {run.id}: {printable(old.name)} → {printable(run.name)}")


@click.command()
@click.argument("run_ref", metavar="RUN")
@click.argument("tags", metavar="TAG...", nargs=-1, required=True)
@db_option
@click.option("--untag", is_flag=True, help="Remove these tags instead of adding them.")
@json_option('One JSON object: {"id", "name", "tags", "note"}.')
def tag(run_ref, tags, db, untag, as_json):
    """Label RUN with TAGs (or remove them with --untag); `antmorph runs --tag T` selects."""
    with open_store(db) as store:
        run = (
            store.tag_run(ref_of(run_ref), remove=tags)
            if untag
            else store.tag_run(ref_of(run_ref), add=tags)
        )
    if as_json:
        echo_json(_labels(run))
        return
    click.echo(printable(f"run {run.id} ({run.name}) tags: {', '.join(run.tags) or '-'}"))


@click.command()
@click.argument("run_ref", metavar="RUN")
@click.argument("text", metavar="TEXT", required=False)
@db_option
@click.option("--clear", is_flag=True, help="Remove the note.")
@json_option('One JSON object: {"id", "name", "tags", "note"} (the note null where there is none).')
def note(run_ref, text, db, clear, as_json):
    """Attach a free-text note to RUN (shown by `antmorph show`); without TEXT, print it."""
    reading = text is None and not clear
    with open_store(db) as store:
        run = (
            store.get_run(ref_of(run_ref))
            if reading
            else store.note_run(ref_of(run_ref), None if clear else text)
        )
    if as_json:
        echo_json(_labels(run))
        return
    if reading:
        click.echo("\n".join(map(printable, (run.note or "").split("\n"))))
        return
    done = "note cleared" if run.note is None else "noted"
    click.echo(f"run {run.id} ({printable(run.name)}): {done}")
