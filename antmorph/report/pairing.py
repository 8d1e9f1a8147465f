"""Which runs of two models share their lineage, and so are compared seed by seed.

Two runs share their lineage when they descend from the same root run (a branch and its
parent's run, or two branches of one parent: CMA-ES and OpenES continuations of one merge), or
when their roots have the same seed and the same configuration but for the merge schedule and
the length (Evolve & Merge and αABCD store the same first generations, bit for bit, up to the
first merge: docs/training.md). Their scores can move together across seeds (in the medium
study, over 5 seeds, three of the four branches' novel scores correlated with αABCD's at
r = 0.73–0.92, the fourth at 0.17, Evolve & Merge's at 0.45), and the design pairs them whatever
the sample shows: :func:`paired_values` lines them up by that shared root, for
:func:`antmorph.report.statistics.compare_paired`.
"""

from __future__ import annotations

import json

import numpy as np

from antmorph.report.statistics import MIN_RUNS

SCHEDULE = ("merge_at", "generations")
"""The settings two runs may differ in and still share their first generations."""


class LineageKeys:
    """A run's lineage key: (root run's seed, root's config less its schedule), with whether the
    root is itself a run (its id), read from the store once per run."""

    def __init__(self, store) -> None:
        self.store = store
        self._roots: dict[int, object] = {}

    def root(self, run):
        if run.id not in self._roots:
            parent = run
            while parent.parent_run_id is not None:
                parent = self.store.get_run(parent.parent_run_id)
            self._roots[run.id] = parent
        return self._roots[run.id]

    def __call__(self, run) -> tuple[int, str]:
        root = self.root(run)
        config = root.config if isinstance(root.config, dict) else {}
        prefix = {k: v for k, v in config.items() if k not in SCHEDULE}
        return root.seed, json.dumps(prefix, sort_keys=True, default=str)


def paired_values(
    a_row, b_row, keys: LineageKeys, metric: str
) -> tuple[np.ndarray, np.ndarray, str] | None:
    """The two rows' per-run values of ``metric`` lined up by lineage, with why, when every run
    of each row has exactly one partner in the other (at least :data:`MIN_RUNS` of them);
    ``None`` when the models are independent (or only some runs pair up)."""
    a = {keys(s.run): s for s in a_row.used}
    b = {keys(s.run): s for s in b_row.used}
    if len(a) != len(a_row.used) or len(b) != len(b_row.used) or set(a) != set(b):
        return None
    if len(a) < MIN_RUNS:
        return None
    order = sorted(a)
    same_root = all(keys.root(a[k].run).id == keys.root(b[k].run).id for k in order)
    reason = (
        "each seed's runs descend from one run"
        if same_root
        else "each seed's runs share their seed and their generations up to the first merge"
    )
    x = np.array([a[k].metric(metric) for k in order], dtype=float)
    y = np.array([b[k].metric(metric) for k in order], dtype=float)
    return x, y, reason


def compare_rows(a_row, b_row, metric: str, keys: LineageKeys, what: str | None = None):
    """Two report rows on one metric: seed by seed where their runs share their lineage
    (:func:`paired_values`), as independent samples otherwise."""
    from antmorph.report.statistics import compare, compare_paired

    lined_up = paired_values(a_row, b_row, keys, metric)
    if lined_up is not None:
        x, y, reason = lined_up
        return compare_paired(metric, a_row.label, b_row.label, x, y, reason, what=what)
    return compare(
        metric, a_row.label, b_row.label, a_row.values(metric), b_row.values(metric), what
    )
