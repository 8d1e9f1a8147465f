"""Facts about operating-system processes that several layers need (standard library only).

:mod:`antmorph.exec` (a worker watching its master) and :mod:`antmorph.store.liveness` (whether a
run's holder still runs) are siblings that must not import each other; both ask here.
"""

from __future__ import annotations

import os


def pid_exists(pid: int) -> bool:
    """Whether a process with this id exists on this host (a zombie counts; so does one this
    process may not signal)."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True
