"""Entry point: the click group every command hangs off, and the one-line error policy."""

from __future__ import annotations

import sys

import click

from antmorph import __version__


class AntmorphGroup(click.Group):
    """Anything a user can get wrong becomes one line on stderr and exit status 1."""

    def invoke(self, ctx: click.Context):
        from antmorph.experiment import RunInterruptedError
        from antmorph.store import StoreError

        try:
            return super().invoke(ctx)
        except RunInterruptedError as interrupted:
            click.echo(
                f"interrupted: {interrupted.generation} generations stored; "
                f"continue with `antmorph resume {interrupted.run_id}`",
                err=True,
            )
            sys.exit(130)
        except (StoreError, ValueError, FileNotFoundError) as error:
            click.echo(f"error: {error}", err=True)
            sys.exit(1)


@click.group(cls=AntmorphGroup, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="antmorph")
def main() -> None:
    """Evolve and merge Hebbian learning rules on the AntBullet quadruped (MuJoCo).

    Every run lives in a SQLite database (./antmorph.db, or --db / $ANTMORPH_DB, which also
    take any SQLAlchemy URL). Start with `antmorph run --preset demo`.
    """


def _register() -> None:
    from antmorph.cli import inspect, render, report, runs

    for command in (
        runs.run, runs.resume, runs.branch, runs.evaluate, report.report,
        inspect.runs, inspect.show, inspect.export, inspect.db, inspect.presets,
        render.render, render.view,
    ):  # fmt: skip
        main.add_command(command)


_register()
