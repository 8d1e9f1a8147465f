"""The ``antmorph`` command line."""

from antmorph.cli.main import main

__all__ = ["main"]
