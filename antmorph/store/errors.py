"""Errors of the run store: each one is a single line a user can act on.

The command line prints ``str(error)`` for any :class:`StoreError` and exits non-zero, so every
message names the database and, where there is one, the command that fixes the problem.
"""

from __future__ import annotations

from antmorph.errors import AntmorphError


class StoreError(AntmorphError):
    """Anything the run store refuses or cannot do."""


class MissingDatabaseError(StoreError, FileNotFoundError):
    """The database does not exist and the caller asked not to create it."""


class NotAnAntmorphDatabaseError(StoreError):
    """The file or database holds something else; it is left untouched."""


class SchemaTooOldError(StoreError):
    """The database was written by an older antmorph; ``antmorph db upgrade`` brings it forward."""


class SchemaTooNewError(StoreError):
    """The database was written by a newer antmorph; this one cannot read it safely."""


class UnknownRunError(StoreError, LookupError):
    """No run has this id or name."""


class UnknownMergeEventError(StoreError, LookupError):
    """No merge event has this id."""


class DuplicateRunNameError(StoreError, ValueError):
    """Run names are unique within a database."""


class RunInProgressError(StoreError):
    """The run's process is alive (fresh heartbeat): a second writer would corrupt its history."""


class InvalidRunNameError(StoreError, ValueError):
    """Run names are not empty and not all digits (those read as run ids)."""


class RunOfAStudyError(StoreError):
    """A study finds its runs by the names its plan gives them: such a run keeps its name."""


class ReadOnlyDatabaseError(StoreError):
    """The database can be read here but not written (a read-only directory or file system)."""

    @classmethod
    def here(cls, location: str) -> ReadOnlyDatabaseError:
        """What every write to such a database says, ``antmorph db upgrade`` included."""
        return cls(
            f"{location} is read-only here (its directory or file system cannot be written): "
            "it can be read, not changed"
        )


class CorruptBlobError(StoreError):
    """A stored blob does not match the checksum written with it: the data changed on disk."""


class DamagedRecordError(StoreError):
    """Stored data that passes its checksum but cannot be what the run wrote: JSON that does not
    parse, a blob whose shape does not fit the run's config (antmorph.store.validity)."""


class RunTakenOverError(StoreError):
    """Another process resumed this run: this one must stop writing it."""


class RunDeletedError(UnknownRunError):
    """The run this process writes was deleted under it (by hand: ``antmorph rm`` refuses a run
    whose holder is alive): it stops at its next commit, and nothing more is stored."""


class RunFinishedError(StoreError):
    """A FINISHED run has no generation left to resume: it is branched or evaluated instead."""
