"""What a run records about the software and machine it ran on (Sacred's host and package info).

Resuming or branching under other versions may change results; :func:`version_differences`
names what changed so the run loop can warn.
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

PACKAGES = ("numpy", "mujoco", "scikit-learn", "sqlalchemy", "antmorph")
THREAD_ENV = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")


def config_hash(config: dict[str, Any]) -> str:
    """SHA-256 of the config as canonical JSON (sorted keys, no spaces)."""
    canonical = json.dumps(config, sort_keys=True, separators=(",", ":"), ensure_ascii=True)
    return hashlib.sha256(canonical.encode()).hexdigest()


def collect_provenance() -> dict[str, Any]:
    """Versions, platform, host, BLAS/thread set-up and the source commit, as JSON-able data."""
    from threadpoolctl import threadpool_info

    versions = {"python": platform.python_version()}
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
        "executable": sys.executable,
        "thread_env": {name: os.environ.get(name) for name in THREAD_ENV},
        "threadpools": threadpool_info(),
        "git": _git_state(),
    }


def version_differences(recorded: dict[str, Any], current: dict[str, Any]) -> list[str]:
    """One line per package whose version differs, e.g. ``numpy 2.4.6 -> 2.5.0``."""
    old, new = recorded.get("versions", {}), current.get("versions", {})
    return [
        f"{name} {old.get(name)} -> {new.get(name)}"
        for name in sorted(old.keys() | new.keys())
        if old.get(name) != new.get(name)
    ]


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
