"""The report as a library call: build_report + write_report on a trained database, without
the CLI, write what `antmorph report` prints and what a study's report task writes."""

from __future__ import annotations

import ast
import json
from pathlib import Path

from conftest import invoke

from antmorph.report import build_report, report_json, write_report
from antmorph.store import RunStore

PACKAGE = Path(__file__).parent.parent / "antmorph"


def test_write_report_writes_table_json_and_figures_that_match_the_cli(trained_db, tmp_path):
    warnings: list[str] = []
    with RunStore(trained_db, create=False) as store:
        runs = [s.run for s in store.list_runs()]
        report = build_report(store, runs, "tiny")
        directory = write_report(report, tmp_path / "out", warn=warnings.append)
    assert directory == tmp_path / "out"
    table = (directory / "table1.txt").read_text()
    assert table.startswith("Table 1: scores under protocol tiny")
    assert "mine" in table and "Lineage" in table
    figures = directory / "figures"
    assert (figures / "training_curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    for line in table.splitlines():  # every figure the text names was written, and only those
        if line.startswith("wrote "):
            assert Path(line[len("wrote ") :]).parent == figures
    named = {Path(line[6:]).name for line in table.splitlines() if line.startswith("wrote ")}
    assert named == {p.name for p in figures.iterdir()}
    assert all(w.startswith("no filmstrips: ") for w in warnings)

    written = json.loads((directory / "report.json").read_text())
    printed = json.loads(
        invoke("report", "--db", trained_db, "--protocol", "tiny", "--json", check=True).stdout
    )
    assert written == printed  # rows, comparisons, protocol; figures [] as without --plots
    assert [row["label"] for row in written["rows"]] == [row.label for row in report.rows]
    assert written == report_json(report)


def test_write_report_without_figures_writes_the_two_files_only(trained_db, tmp_path):
    with RunStore(trained_db, create=False) as store:
        report = build_report(store, [store.get_run("mine")], "tiny")
        write_report(report, tmp_path / "r", figures=False)
    assert sorted(p.name for p in (tmp_path / "r").iterdir()) == ["report.json", "table1.txt"]
    assert "wrote " not in (tmp_path / "r" / "table1.txt").read_text()


def _imports(package: str) -> set[tuple[str, str]]:
    found = set()
    for path in (PACKAGE / package).rglob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.module:
                found.add((path.name, node.module))
            elif isinstance(node, ast.Import):
                found.update((path.name, alias.name) for alias in node.names)
    return found


def test_the_report_and_study_layers_never_import_the_cli():
    report = {
        (f, m) for f, m in _imports("report") if m.startswith(("antmorph.cli", "antmorph.study"))
    }
    study = {(f, m) for f, m in _imports("study") if m.startswith("antmorph.cli")}
    assert not report and not study, (report, study)
