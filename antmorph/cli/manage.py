"""Commands that manage runs: rm, rename, tag, note.

A run is named by its id (digits) or its name (never all digits). Each command is one
transaction: it happens completely or not at all, and no other run changes.
"""

from __future__ import annotations

import click

from antmorph.cli.options import db_option, open_store
from antmorph.text import plural, printable
from antmorph.text import run_ref as ref_of


@click.command()
@click.argument("run_refs", metavar="RUN...", nargs=-1, required=True)
@db_option
@click.option("--yes", "-y", is_flag=True, help="Do not ask before deleting branches too.")
def rm(run_refs, db, yes):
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
    for run in deleted:
        click.echo(f"deleted run {run.id} ({printable(run.name)})")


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
def rename(run_ref, new_name, db):
    """Give RUN a new name (unique; not all digits, which would read as an id). A running run
    can be renamed: its process names it by id, and its last line gives the new name. A run of
    a study keeps the name the study's plan gives it (the study finds it by that name)."""
    with open_store(db) as store:
        old = store.get_run(ref_of(run_ref))
        run = store.rename_run(old.id, new_name)
    click.echo(f"run {run.id}: {printable(old.name)} → {printable(run.name)}")


@click.command()
@click.argument("run_ref", metavar="RUN")
@click.argument("tags", metavar="TAG...", nargs=-1, required=True)
@db_option
@click.option("--untag", is_flag=True, help="Remove these tags instead of adding them.")
def tag(run_ref, tags, db, untag):
    """Label RUN with TAGs (or remove them with --untag); `antmorph runs --tag T` selects."""
    with open_store(db) as store:
        run = (
            store.tag_run(ref_of(run_ref), remove=tags)
            if untag
            else store.tag_run(ref_of(run_ref), add=tags)
        )
    click.echo(printable(f"run {run.id} ({run.name}) tags: {', '.join(run.tags) or '-'}"))


@click.command()
@click.argument("run_ref", metavar="RUN")
@click.argument("text", metavar="TEXT", required=False)
@db_option
@click.option("--clear", is_flag=True, help="Remove the note.")
def note(run_ref, text, db, clear):
    """Attach a free-text note to RUN (shown by `antmorph show`); without TEXT, print it."""
    with open_store(db) as store:
        if text is None and not clear:
            run = store.get_run(ref_of(run_ref))
            click.echo("\n".join(map(printable, (run.note or "").split("\n"))))
            return
        run = store.note_run(ref_of(run_ref), None if clear else text)
    done = "note cleared" if run.note is None else "noted"
    click.echo(f"run {run.id} ({printable(run.name)}): {done}")
