"""Reports from the store: Table 1 and breakdowns (rich tables), figures (PNG), exports.

:func:`build_report` reads a report from an open store; :func:`write_report` writes its files
(table1.txt, report.json, figures/), :func:`render_text` prints it, :func:`write_figures` draws
its figures (all in :mod:`antmorph.report.build`, imported on first use so that importing one
module of the package, such as ``export``, stays cheap). Nothing here imports the CLI or the
study layer."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from antmorph.report.build import (
        Report,
        build_report,
        render_text,
        report_json,
        write_figures,
        write_report,
    )

__all__ = ["Report", "build_report", "render_text", "report_json", "write_figures", "write_report"]


def __getattr__(name: str):
    if name in __all__:
        from antmorph.report import build

        return getattr(build, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
