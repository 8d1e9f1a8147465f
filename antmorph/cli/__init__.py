"""The ``antmorph`` command line (loaded under :func:`antmorph.cli.startup.loading`: Ctrl-C while
it loads is one line and exit status 130, as at any later moment)."""

from antmorph.cli.startup import loading

with loading():
    from antmorph.cli.main import main

__all__ = ["main"]
