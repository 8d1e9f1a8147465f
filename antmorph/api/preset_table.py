"""The named models of ``antmorph run --preset`` from Python, as ``antmorph presets --json``
lists them: what a script reads before it trains one (``lab.train(preset, **settings)``)."""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import pandas as pd


def presets() -> pd.DataFrame:
    """One row per preset, indexed by its name, in the table's order (the paper's models first):
    ``preset``, ``model``, ``optimizer``, ``description``, ``parameters`` and
    ``parameters_after_merges`` (the genome's length at the start and after the last merge),
    then every setting of its config as ``config.<name>``, the flat names ``train`` and
    ``--set`` take (lists as tuples), as ``db.runs()`` shows a run's. Each cell holds the value
    itself (``object`` columns: an integer stays one, ``None`` where a model has no such
    setting, as static's ``n_rules``), so a row's settings read back are the preset."""
    import pandas as pd

    from antmorph.evolution.presets import summaries

    rows = []
    for summary in summaries():
        row = {key: value for key, value in summary.items() if key != "config"}
        row.update(
            {
                f"config.{name}": tuple(value) if isinstance(value, list) else value
                for name, value in summary["config"].items()
            }
        )
        rows.append(row)
    return pd.DataFrame(rows, dtype=object).set_index("preset", drop=False).rename_axis(None)
