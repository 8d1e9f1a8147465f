"""``python -m antmorph`` is the ``antmorph`` command."""

from antmorph.cli import main

main()
