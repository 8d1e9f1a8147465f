"""Files written whole or not at all.

A file antmorph writes (an export, a figure, a video) is written to a temporary file beside its
target and renamed onto it only once complete: a full disk, a file-size limit, an error or Ctrl-C
halfway leaves the target as it was (absent, or the previous version) and no temporary file,
never an empty or truncated one that looks like a result. The rename is atomic within one file
system, which "beside the target" guarantees.

The rename is also a safe point (:mod:`antmorph.interrupts`): a Ctrl-C or SIGTERM that a
finalizer swallowed while the file was being made stops the command there, so a command told to
stop does not go on to leave a new result behind (``report`` stops at its next file, ``export``
and ``render`` leave the target as it was).

A target that exists and is not a regular file (``/dev/stdout``, ``/dev/full``, a FIFO) is
written in place: it cannot be replaced, and renaming onto a device node would replace the node.
"""

from __future__ import annotations

import contextlib
import os
import stat
from collections.abc import Iterator
from pathlib import Path

from antmorph import interrupts

PARTIAL = ".partial-"
"""Between a target's stem and its suffix in the temporary file's name (``walk.partial-42.mp4``:
the suffix stays last, for writers that pick the format from it)."""


@contextlib.contextmanager
def replacing(target: str | os.PathLike[str]) -> Iterator[Path]:
    """A path to write ``target``'s new content to; it becomes ``target`` when the block ends,
    and is removed if the block raises (Ctrl-C included). An ``OSError`` names ``target``."""
    target = Path(target)
    if target.is_symlink():  # the file it names is replaced, not the link
        target = target.resolve()
    if _is_special(target):
        try:
            yield target
        except OSError as error:
            raise _naming(error, target) from error
        return
    partial = target.with_name(f"{target.stem}{PARTIAL}{os.getpid()}{target.suffix}")
    try:
        yield partial
        interrupts.safe_point()  # told to stop: the target stays as it was
        os.replace(partial, target)
    except OSError as error:
        _remove(partial)
        raise _naming(error, target) from error
    except BaseException:
        _remove(partial)
        raise


def write_text(target: str | os.PathLike[str], text: str) -> None:
    """``target`` holds ``text`` afterwards, or is as it was: see :func:`replacing`."""
    with replacing(target) as path:
        flags = os.O_WRONLY | os.O_CREAT | (os.O_TRUNC if path == Path(target) else os.O_EXCL)
        with open(os.open(path, flags, 0o666), "w", encoding="utf-8") as handle:
            handle.write(text)
            handle.flush()
            if path != Path(target):  # on disk before the rename makes it the result
                os.fsync(handle.fileno())


def _naming(error: OSError, target: Path) -> OSError:
    """The error as if writing ``target`` had failed (not a temporary name the user never
    typed): 'walk.mp4: No space left on device'."""
    return OSError(error.errno, error.strerror or str(error), os.fspath(target))


def _is_special(path: Path) -> bool:
    try:
        return not stat.S_ISREG(path.stat().st_mode)
    except FileNotFoundError:
        return False


def _remove(path: Path) -> None:
    with contextlib.suppress(FileNotFoundError):
        os.remove(path)
