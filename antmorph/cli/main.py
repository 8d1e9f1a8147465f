"""Entry point: the click group every command hangs off."""

from __future__ import annotations

import click

from antmorph import __version__


@click.group(context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="antmorph")
def main() -> None:
    """Evolve and merge Hebbian learning rules on the AntBullet quadruped (MuJoCo)."""
