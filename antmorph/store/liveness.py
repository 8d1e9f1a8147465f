"""Who holds a run, and whether that process is still alive.

A RUNNING run records its holder: the host name, the process id and that process's start
identity (the kernel's boot id, the pid namespace and the start time in clock ticks from
``/proc/<pid>/stat``). On the same host and pid namespace the holder's liveness is a fact, not a
guess: the holder is alive exactly when a process with that pid exists and started at that
moment, so a recycled pid is not mistaken for the holder and a reboot frees every run at once.
A holder on another host (or where ``/proc`` is not available) cannot be checked; there the
heartbeat decides, as before: a run whose heartbeat is older than the grace period is dead.
"""

from __future__ import annotations

import enum
import os
import socket
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path

from antmorph.processes import pid_exists


class Liveness(str, enum.Enum):
    """What is known about a RUNNING run's process."""

    ALIVE = "alive"  # its holder runs on this host (checked in /proc)
    GONE = "gone"  # its holder is not running on this host: the run is free at once
    UNKNOWN = "unknown"  # another host, or no holder recorded: the heartbeat decides


@dataclass(frozen=True)
class Holder:
    """The process that writes a run: host, pid and start identity (``None`` off Linux)."""

    host: str
    pid: int
    start: str | None

    def describe(self) -> str:
        return f"process {self.pid} on {self.host}"


def this_process() -> Holder:
    """The holder this process writes into the runs it creates or resumes."""
    pid = os.getpid()
    return Holder(socket.gethostname(), pid, _start_identity(pid))


def liveness(holder: Holder | None) -> Liveness:
    """Whether ``holder`` is known alive, known gone, or cannot be checked from here."""
    if holder is None or holder.pid is None:
        return Liveness.UNKNOWN
    me = this_process()
    if holder.host != me.host:
        return Liveness.UNKNOWN
    if holder.start is None or me.start is None:
        # No start identity (not Linux): a missing pid is gone; an existing one may be recycled.
        return Liveness.UNKNOWN if pid_exists(holder.pid) else Liveness.GONE
    boot, namespace, _ = holder.start.split("/", 2)
    my_boot, my_namespace, _ = me.start.split("/", 2)
    if boot != my_boot:
        return Liveness.GONE  # the machine rebooted since: no process of then survives
    if namespace != my_namespace:
        return Liveness.UNKNOWN  # another container on this kernel: its pids are not ours
    return Liveness.ALIVE if _start_identity(holder.pid) == holder.start else Liveness.GONE


def is_this_process(holder: Holder | None) -> bool:
    return holder is not None and holder == this_process()


@lru_cache(maxsize=1)
def _boot_and_namespace() -> str | None:
    try:
        boot = Path("/proc/sys/kernel/random/boot_id").read_text().strip()
        namespace = os.readlink("/proc/self/ns/pid")
    except OSError:
        return None
    return f"{boot}/{namespace}"


def _start_identity(pid: int) -> str | None:
    """``boot id/pid namespace/start ticks`` of a live pid; ``None`` if it does not exist or
    there is no /proc."""
    prefix = _boot_and_namespace()
    if prefix is None:
        return None
    try:
        stat = Path(f"/proc/{pid}/stat").read_text()
    except OSError:
        return None
    # The command name (field 2) may contain spaces and parentheses: split after the last ')'.
    fields = stat.rsplit(")", 1)[1].split()
    if fields[0] in ("Z", "X"):  # a zombie has exited; only its exit status is left
        return None
    return f"{prefix}/{fields[19]}"
