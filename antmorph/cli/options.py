"""Options shared by several commands: the database and the executor."""

from __future__ import annotations

import click

db_option = click.option(
    "--db",
    envvar="ANTMORPH_DB",
    default=None,
    metavar="PATH|URL",
    help="Database file or SQLAlchemy URL [default: $ANTMORPH_DB or ./antmorph.db].",
)

executor_options = [
    click.option(
        "--workers",
        type=click.IntRange(min=1),
        default=None,
        help="Rollout workers [default: one per core].",
    ),
    click.option(
        "--executor",
        "executor_kind",
        type=click.Choice(["pool", "serial", "ray"]),
        default="pool",
        show_default=True,
        help="Where rollouts run: worker processes, this process, or Ray.",
    ),
    click.option(
        "--ray-address",
        default=None,
        metavar="ADDRESS",
        help="Ray cluster to join (e.g. ray://head:10001) [default: a local Ray instance].",
    ),
]


def with_executor_options(command):
    for option in reversed(executor_options):
        command = option(command)
    return command


def open_store(db: str | None, *, create: bool = False):
    from antmorph.store import RunStore

    return RunStore(db, create=create)


def make_executor(kind: str, workers: int | None, ray_address: str | None):
    """The executor the options ask for (results do not depend on the choice)."""
    if kind == "serial":
        from antmorph.exec import SerialExecutor

        return SerialExecutor()
    if kind == "ray":
        try:
            from antmorph.exec.ray_executor import RayExecutor
        except ImportError:
            raise ValueError("--executor ray needs Ray: pip install 'antmorph[ray]'") from None
        return RayExecutor(workers=workers, address=ray_address)
    from antmorph.exec import PoolExecutor

    return PoolExecutor(workers)
