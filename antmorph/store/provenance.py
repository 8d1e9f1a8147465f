"""What a run records about the software and machine it ran on (Sacred's host and package info).

Resuming or branching under other versions may change results; :func:`version_differences`
names what changed so the run loop can warn.

A record says what was installed, not where or for whom: the interpreter and each thread pool's
library are recorded relative to the environment's prefix (``sys.prefix``) where they lie under
it (``bin/python``, not ``/home/ada/proj/.venv/bin/python``), and the thread pools in one fixed
order rather than the order the libraries happened to load in, so that identical installs record
identical provenance (a run started by ``run`` and resumed by ``resume`` among them). Records
made before kept absolute paths in load order; :func:`comparable` reads either kind as this
install records it, so comparisons name real changes only.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import socket
import subprocess
import sys
from importlib import metadata
from pathlib import Path
from typing import Any

PACKAGES = ("numpy", "mujoco", "numba", "scikit-learn", "sqlalchemy", "cma", "antmorph")
THREAD_ENV = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")
MACHINE_KEYS = ("hostname", "platform", "machine", "cpu_count", "executable")
"""What :func:`provenance_differences` compares besides versions, threads and the commit."""


def config_hash(config: dict[str, Any]) -> str:
    """SHA-256 of the config as canonical JSON (sorted keys, no spaces)."""
    canonical = json.dumps(config, sort_keys=True, separators=(",", ":"), ensure_ascii=True)
    return hashlib.sha256(canonical.encode()).hexdigest()


def collect_provenance() -> dict[str, Any]:
    """Versions, platform, host, BLAS/thread set-up and the source commit, as JSON-able data."""
    from threadpoolctl import threadpool_info

    versions: dict[str, str | None] = {"python": platform.python_version()}
    for package in PACKAGES:
        try:
            versions[package] = metadata.version(package)
        except metadata.PackageNotFoundError:
            versions[package] = None
    return {
        "versions": versions,
        "platform": platform.platform(),
        "machine": platform.machine(),
        "hostname": socket.gethostname(),
        "cpu_count": os.cpu_count(),
        "executable": installed_path(sys.executable),
        "thread_env": {name: os.environ.get(name) for name in THREAD_ENV},
        "threadpools": thread_pools(threadpool_info()),
        "cpu": cpu_info(),
        "git": _git_state(),
    }


def installed_path(path: Any) -> Any:
    """``path`` relative to this environment's prefix when it lies under it (``bin/python``),
    else as it is: what the install is, without the directory (and user name) it sits in."""
    if not isinstance(path, str) or not os.path.isabs(path):
        return path
    prefix = Path(sys.prefix)
    try:
        return Path(path).relative_to(prefix).as_posix()
    except ValueError:
        return path


def thread_pools(pools: Any) -> Any:
    """threadpoolctl's pools with their libraries' paths as :func:`installed_path` gives them,
    sorted by API, library and path: not in the order the libraries loaded, which differs
    between processes of one install."""
    if not isinstance(pools, list):
        return pools
    shown = [
        {**pool, "filepath": installed_path(pool.get("filepath"))}
        if isinstance(pool, dict) and "filepath" in pool
        else pool
        for pool in pools
    ]

    def key(pool: Any) -> tuple[str, ...]:
        if not isinstance(pool, dict):
            return ("~", json.dumps(pool, sort_keys=True, default=str))
        fields = ("user_api", "internal_api", "filepath", "prefix", "version")
        return tuple(str(pool.get(field) or "") for field in fields)

    return sorted(shown, key=key)


def comparable(provenance: dict[str, Any]) -> dict[str, Any]:
    """A stored provenance record as this install records one: the interpreter's and the thread
    pools' paths relative to this environment's prefix where they lie under it, the pools in
    :func:`thread_pools`' order. An older record (absolute paths, load order) of this very
    install then equals a new one; one made in another environment keeps its absolute paths,
    and differs, as it should."""
    if not isinstance(provenance, dict):
        return provenance
    found = dict(provenance)
    if "executable" in found:
        found["executable"] = installed_path(found["executable"])
    if "threadpools" in found:
        found["threadpools"] = thread_pools(found["threadpools"])
    return found


def cpu_info() -> dict[str, Any]:
    """The CPU model and its feature flags (``/proc/cpuinfo``; elsewhere the platform's name):
    BLAS and numba pick their kernels by them, which can change the last bits of a result."""
    model, flags = platform.processor() or None, None
    try:
        text = Path("/proc/cpuinfo").read_text(errors="replace")
    except OSError:
        text = ""
    for line in text.splitlines():
        key, _, value = line.partition(":")
        key = key.strip()
        if key == "model name":
            model = value.strip() or model
        elif key in ("flags", "Features") and flags is None:  # x86, ARM
            flags = sorted(set(value.split()))
    return {"model": model, "flags": flags}


def version_differences(recorded: dict[str, Any], current: dict[str, Any]) -> list[str]:
    """One line per package whose version differs, e.g. ``numpy 2.4.6 -> 2.5.0``; a package
    the record does not name (an older antmorph tracked fewer) is not a difference."""
    old, new = recorded.get("versions", {}), current.get("versions", {})
    return [
        f"{name} {old.get(name)} -> {new.get(name)}"
        for name in sorted(old.keys())
        if old.get(name) != new.get(name)
    ]


def provenance_differences(recorded: dict[str, Any], current: dict[str, Any]) -> list[str]:
    """What changed from one provenance record to the next: package versions
    (:func:`version_differences`), then the host, platform, interpreter, thread settings and
    source commit, one short line each (``hostname vm -> lab2``); paths as :func:`comparable`
    reads them, so that a record with absolute paths is not a change from this install."""
    recorded, current = comparable(recorded), comparable(current)
    lines = version_differences(recorded, current)
    for key in MACHINE_KEYS:
        if recorded.get(key) != current.get(key):
            lines.append(f"{key} {recorded.get(key)} -> {current.get(key)}")
    old_env, new_env = recorded.get("thread_env") or {}, current.get("thread_env") or {}
    for name in sorted(old_env.keys() | new_env.keys()):
        if old_env.get(name) != new_env.get(name):
            lines.append(f"{name} {old_env.get(name)} -> {new_env.get(name)}")
    old_source, new_source = source_commit(recorded), source_commit(current)
    if old_source != new_source:
        lines.append(f"source {old_source} -> {new_source}")
    return lines


def source_commit(provenance: dict[str, Any]) -> str:
    """The source commit a provenance names (``9811bc7``, ``9811bc7+dirty``), or ``-``."""
    git = provenance.get("git")
    if not isinstance(git, dict) or not git.get("commit"):
        return "-"
    return str(git["commit"])[:7] + ("+dirty" if git.get("dirty") else "")


def _git_state() -> dict[str, Any] | None:
    """Commit and dirty flag of the antmorph checkout, if it runs from one."""
    source = Path(__file__).resolve().parents[2]
    if not (source / ".git").exists():
        return None
    try:
        commit = subprocess.run(
            ["git", "-C", str(source), "rev-parse", "HEAD"],
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
        ).stdout.strip()
        status = subprocess.run(
            ["git", "-C", str(source), "status", "--porcelain", "--untracked-files=no"],
            capture_output=True,
            text=True,
            timeout=5,
            check=True,
        ).stdout
    except (OSError, subprocess.SubprocessError):
        return None
    return {"commit": commit, "dirty": bool(status.strip())}
