"""Entry point: the click group every command hangs off, and the one-line error policy."""

from __future__ import annotations

import os
import sys

import click

from antmorph import __version__

TRACEBACK_ENV = "ANTMORPH_TRACEBACK"
"""Set to 1 to see the traceback behind an `error:` line (for bug reports)."""


class AntmorphGroup(click.Group):
    """Anything a user can get wrong, or that the machine refuses (a full disk, a database that
    will not connect, workers that keep dying), becomes one line on stderr and exit status 1.
    The line says what failed and where; the traceback is for ``ANTMORPH_TRACEBACK=1``."""

    def invoke(self, ctx: click.Context):
        from antmorph.experiment import RunInterruptedError
        from antmorph.text import command, plural

        try:
            return super().invoke(ctx)
        except RunInterruptedError as interrupted:
            click.echo(
                f"interrupted: {plural(interrupted.generation, 'generation')} stored; "
                f"continue with `{command('resume', interrupted.run_id)}`",
                err=True,
            )
            sys.exit(130)
        except BrokenPipeError:  # `antmorph runs | head`: the reader left, nothing to say
            _silence_stdout()
            sys.exit(1)
        except click.exceptions.Exit:
            raise
        except Exception as error:
            message = one_line_error(error)
            if message is None or os.environ.get(TRACEBACK_ENV):
                raise
            click.echo(f"error: {message}", err=True)
            sys.exit(1)


def one_line_error(error: BaseException) -> str | None:
    """The message for an error a user can act on; ``None`` for a bug (its traceback shows)."""
    from sqlalchemy.exc import SQLAlchemyError

    from antmorph.exec import WorkerDeathError
    from antmorph.store import StoreError

    if isinstance(error, click.UsageError):
        return _usage(error)
    if isinstance(error, click.ClickException):
        return error.format_message()
    if isinstance(error, OSError) and not isinstance(error, StoreError):
        return _os_error(error)
    if isinstance(error, SQLAlchemyError):
        return f"database error: {_one_line(getattr(error, 'orig', None) or error)}"
    if isinstance(error, (StoreError, ValueError, WorkerDeathError)):
        return _one_line(error)
    return None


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
    from antmorph.cli import inspect, manage, render, report, runs, study, verify

    for command in (
        runs.run, runs.resume, runs.branch, runs.evaluate, report.report, report.compare,
        inspect.runs, inspect.show, inspect.export, inspect.db, inspect.presets,
        render.render, render.view,
        manage.rm, manage.rename, manage.tag, manage.note, study.study, verify.verify,
    ):  # fmt: skip
        main.add_command(command)


_register()
