"""docs/api.md runs as written: its Python blocks in order in one namespace, the `antmorph`
lines of its shell blocks as real commands, in a fresh directory (./antmorph.db)."""

from __future__ import annotations

import os
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

DOCS = Path(__file__).resolve().parents[1] / "docs"
BLOCK = re.compile(r"^```(python|bash)\n(.*?)^```", re.S | re.M)


def blocks(page: str) -> list[tuple[str, str]]:
    """(language, code) of every fenced python or bash block, in order."""
    return BLOCK.findall((DOCS / page).read_text())


def _command(line: str, cwd: Path) -> None:
    """One `antmorph ...` line as a user runs it (a new process, ./antmorph.db), rendering
    through the GL back end the machine has."""
    from antmorph.render.backend import backend

    env = {k: v for k, v in os.environ.items() if k != "ANTMORPH_DB"}
    args = shlex.split(line)
    if args[1] == "render":
        env["MUJOCO_GL"] = backend()
    done = subprocess.run(
        [sys.executable, "-m", "antmorph", *args[1:]],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, f"{line}\n{done.stderr}"
    assert "Traceback" not in done.stderr, done.stderr


@pytest.mark.e2e
@pytest.mark.render
@pytest.mark.slow
def test_the_api_walk_through_runs_as_written(tmp_path, monkeypatch):
    found = blocks("api.md")
    assert [lang for lang, _ in found].count("python") >= 8
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("ANTMORPH_DB", raising=False)
    namespace: dict = {"__name__": "__api_md__"}
    for lang, code in found:
        if lang == "python":
            exec(compile(code, "docs/api.md", "exec"), namespace)
            continue
        for line in code.splitlines():
            if line.startswith("antmorph "):
                _command(line, tmp_path)
    assert (tmp_path / "curves.png").stat().st_size > 10_000
    assert (tmp_path / "walker-0.mp4").stat().st_size > 10_000
    assert (tmp_path / "best.npz").exists() and (tmp_path / "walker-0.npz").exists()
