"""Entry point: the click group every command hangs off, the one-line error policy, and the
one-line Ctrl-C policy, which SIGTERM follows too."""

from __future__ import annotations

import os
import shlex
import signal
import sys
import threading
from collections.abc import Iterator
from typing import NoReturn

import click

from antmorph import interrupts
from antmorph.cli import signals
from antmorph.version import __version__

TRACEBACK_ENV = "ANTMORPH_TRACEBACK"
"""Set to 1 to see the traceback behind an `error:` line (for bug reports)."""

STARTING = "interrupted during start-up: nothing was read or stored"

READ_ONLY = frozenset(
    {"runs", "show", "diff", "export", "presets", "report", "compare", "render", "view", "verify"}
    | {"dashboard"}
)
"""Commands that never change the database (export, report and render write files: atomically)."""


class AntmorphGroup(click.Group):
    """Anything a user can get wrong, or that the machine refuses (a full disk, a database that
    will not connect, workers that keep dying), becomes one line on stderr and exit status 1.
    The line says what failed and where; the traceback is for ``ANTMORPH_TRACEBACK=1``.

    Ctrl-C, at any moment and in any command, is one ``interrupted: …`` line saying what is
    stored and how to continue, and exit status 130 (click's own would be ``Aborted!`` and 1).
    SIGTERM to the command line is Ctrl-C too (the chunk or generation in flight finished or
    dropped, a run INTERRUPTED and resumable), with exit status 143."""

    def main(self, args=None, *rest, **extra):
        self.argv = list(sys.argv[1:] if args is None else args)  # "the same command", to retype
        command_line = args is None and _is_the_command_line()
        if command_line:  # a program that calls main() keeps its own SIGTERM and hook
            signal.signal(signal.SIGTERM, signals.terminated)
            sys.unraisablehook = interrupts.unraisable  # an interrupt a finalizer swallowed
        try:
            return super().main(args, *rest, **extra)
        finally:
            if command_line:  # its command is over: Python winding down is not interrupted
                signal.signal(signal.SIGINT, signal.SIG_IGN)
                signal.signal(signal.SIGTERM, signal.SIG_IGN)

    def make_context(self, info_name, args, parent=None, **extra) -> click.Context:
        try:
            return super().make_context(info_name, args, parent=parent, **extra)
        except KeyboardInterrupt:
            _exit_interrupted(STARTING)
        except click.exceptions.NoArgsIsHelpError:
            raise  # bare `antmorph`: the help, as click shows it
        except click.UsageError as error:  # before any command (`antmorph --db x runs`)
            if os.environ.get(TRACEBACK_ENV):
                raise
            from antmorph.text import cut_long_words, printable

            message = self._misplaced(error) or _usage(error)
            click.echo(f"error: {cut_long_words(printable(message))}", err=True)
            sys.exit(1)

    def _misplaced(self, error: click.UsageError) -> str | None:
        """For an option a command takes given before the command (``antmorph --db X runs``,
        as ``git -C`` would be): the line that says so and the command line that works."""
        option = getattr(error, "option_name", None)
        if option is None:
            return None
        ctx = click.Context(self)
        taken = {
            name for command in _commands(self, ctx) for p in command.params for name in p.opts
        }
        if option not in taken:
            return None
        args = self.argv
        named = self.list_commands(ctx)
        at = next((i for i, arg in enumerate(args) if arg in named), None)
        misplaced = f"{option} is an option of a command: it goes after the command's name"
        if at is None:  # no command named
            return misplaced
        command: click.Command = self
        end = at
        while isinstance(command, click.Group) and end < len(args):
            sub = command.get_command(ctx, args[end])  # `study` then `list`: the whole path
            if sub is None:
                break
            command, end = sub, end + 1
        if isinstance(command, click.Group):  # only its group named
            return misplaced
        fixed = shlex.join(["antmorph", *args[at:end], *args[:at], *args[end:]])
        return f"{option} is an option of the command, not of antmorph: `{fixed}`"

    def invoke(self, ctx: click.Context):
        try:
            done = super().invoke(ctx)
            interrupts.safe_point()  # stopped after its last safe point: exit 130/143, not 0
            return done
        except KeyboardInterrupt:
            _exit_interrupted(self._interrupted(ctx))
        except BrokenPipeError:  # `antmorph runs | head`: the reader left, nothing to say
            _silence_stdout()
            sys.exit(1)
        except click.exceptions.Exit:
            raise
        except Exception as error:
            interrupted = _stopped_work(error, self._again())
            if interrupted is not None:
                _exit_interrupted(interrupted)
            message = one_line_error(error)
            if message is None or os.environ.get(TRACEBACK_ENV):
                raise
            from antmorph.text import cut_long_words, printable  # light: re and shlex

            # no 100 kB echo, and no escape sequence of a name or a path sent to the terminal
            click.echo(f"error: {cut_long_words(printable(message))}", err=True)
            sys.exit(1)

    def _interrupted(self, ctx: click.Context) -> str:
        """The ``interrupted:`` line for Ctrl-C (for the run loop's or the evaluation's report
        of one: :func:`_stopped_work`)."""
        from antmorph.text import command

        name = ctx.invoked_subcommand
        if name in ("run", "resume", "branch"):
            return (
                "interrupted: every generation committed before it is kept, nothing half-done; "
                f"`{command('runs')}` shows the run, `antmorph resume RUN` continues it"
            )
        if name in ("evaluate", "study"):
            return (
                "interrupted: everything committed before it is kept, nothing half-done; the "
                f"same command continues: `{self._again()}`"
            )
        if name == "db" and self._after("db") in ("check", "backup"):  # one reads, one copies
            name = self._after("db")
        if name == "backup":
            return "interrupted: nothing was changed, and no backup file is left"
        if name in READ_ONLY or name == "check":
            return "interrupted: nothing was changed, and no file is left half-written"
        if name is None:
            return STARTING
        return (
            f"interrupted: `antmorph {name}` changes the database in one transaction, whole or "
            f"not at all; `{command('runs')}` shows which"
        )

    def _after(self, group: str) -> str | None:
        """The word that follows ``group`` on the command line (its subcommand), if any."""
        args = getattr(self, "argv", [])
        return next((args[i + 1] for i, a in enumerate(args[:-1]) if a == group), None)

    def _again(self) -> str:
        return shlex.join(["antmorph", *getattr(self, "argv", ())])


def _stopped_work(error: Exception, again: str) -> str | None:
    """What a run or an evaluation stopped by Ctrl-C left stored, and how to continue it.
    (Their modules are looked up, not imported: an error raised before they were loaded is
    neither, and a one-line error should not wait a second for MuJoCo to load.)"""
    from antmorph.text import command, plural

    loop = sys.modules.get("antmorph.evolution.loop")
    evaluate = sys.modules.get("antmorph.evolution.evaluation")
    if loop is not None and isinstance(error, loop.RunInterruptedError):
        who = f"run {error.run_id}" + ("" if error.name is None else f" ({error.name})")
        done = (
            f"{error.generation:,} of {plural(error.total, 'generation')}"
            if error.total
            else plural(error.generation, "generation")
        )
        again = command("resume", error.run_id)
        return f"interrupted: {who}: {done} stored; continue with `{again}`"
    if evaluate is not None and isinstance(error, evaluate.EvaluationInterruptedError):
        run, protocol = error.run, error.protocol
        return (
            f"interrupted: run {run.id} ({run.name}): {error.stored:,} of "
            f"{plural(protocol.size, 'episode')} of protocol {protocol.name} stored; the same "
            f"command continues: `{again}`"
        )
    return None


def _commands(group: click.Group, ctx: click.Context) -> Iterator[click.Command]:
    """Every command under ``group``, those of its subgroups (``study create``) included."""
    for name in group.list_commands(ctx):
        command = group.get_command(ctx, name)
        if isinstance(command, click.Group):
            yield from _commands(command, ctx)
        elif command is not None:
            yield command


def _is_the_command_line() -> bool:
    """Whether this process is `antmorph` itself (the console script or ``python -m antmorph``,
    in its main thread), not a program that calls :func:`main`."""
    script = os.path.basename(sys.argv[0]) if sys.argv else ""
    main_thread = threading.current_thread() is threading.main_thread()
    return main_thread and (script == "antmorph" or sys.argv[0].endswith("antmorph/__main__.py"))


def _exit_interrupted(line: str) -> NoReturn:
    from antmorph.text import printable

    click.echo(printable(line), err=True)
    sys.exit(signals.interrupted_status())


def one_line_error(error: BaseException) -> str | None:
    """The message for an error a user can act on; ``None`` for a bug (its traceback shows)."""
    from sqlalchemy.exc import SQLAlchemyError

    from antmorph.cli.options import SPELLING
    from antmorph.errors import AntmorphError
    from antmorph.store import MissingDatabaseError, StoreError

    if isinstance(error, MissingDatabaseError):  # a first command, or a mistyped path
        from antmorph.text import command

        return f"{error}; `{command('run', '--preset', 'demo')}` makes one, or name yours with --db"
    if isinstance(error, click.UsageError):
        return _usage(error)
    if isinstance(error, click.ClickException):
        return error.format_message()
    if isinstance(error, OSError) and not isinstance(error, StoreError):
        return _os_error(error)
    if isinstance(error, SQLAlchemyError):
        return f"database error: {_one_line(getattr(error, 'orig', None) or error)}"
    if isinstance(error, AntmorphError):  # a store's refusal, a ConfigError, dying workers
        return _one_line(error.message(SPELLING))
    return None  # anything else (a ValueError from numpy, a KeyError) is a bug


def _usage(error: click.UsageError) -> str:
    """click's three-line usage error as one line that still points at --help."""
    command = error.ctx.command_path if error.ctx is not None else "antmorph"
    return f"{_one_line(error.format_message())} (see `{command} --help`)"


def _os_error(error: OSError) -> str:
    """'cannot write /dev/full: No space left on device' rather than '[Errno 28] ...'."""
    reason = error.strerror or str(error)
    if error.filename is None:
        return reason
    return f"{os.fsdecode(error.filename)}: {reason}"


def _one_line(error: object) -> str:
    """A short multi-line message (a driver's hint on a second line) joined; a long one cut."""
    lines = [line.strip() for line in str(error).splitlines() if line.strip()]
    return "; ".join(lines) if len(lines) <= 3 else lines[0]


def _silence_stdout() -> None:
    """Python would report the broken pipe again when it flushes stdout at exit."""
    devnull = os.open(os.devnull, os.O_WRONLY)
    os.dup2(devnull, sys.stdout.fileno())


@click.group(cls=AntmorphGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="antmorph")
def main() -> None:
    """Evolve and merge Hebbian learning rules on the AntBullet quadruped (MuJoCo).

    Every run lives in a SQLite database (./antmorph.db, or --db / $ANTMORPH_DB, which also
    take any SQLAlchemy URL). Start with `antmorph run --preset demo`.
    """


def _register() -> None:
    from antmorph.cli import dashboard, diff, inspect, manage, render, report, runs, study, verify

    for command in (
        runs.run,
        runs.resume,
        runs.branch,
        runs.evaluate,
        report.report,
        report.compare,
        inspect.runs,
        inspect.show,
        diff.diff,
        inspect.export,
        inspect.db,
        inspect.presets,
        render.render,
        render.view,
        manage.rm,
        manage.rename,
        manage.tag,
        manage.note,
        study.study,
        verify.verify,
        dashboard.dashboard,
    ):
        main.add_command(command)


_register()
