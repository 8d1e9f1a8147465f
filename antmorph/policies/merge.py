"""Merging rules with K-Means: similar rules become one, connections follow their cluster.

Settings (the paper says only "K-Means"; scikit-learn's ``KMeans`` changed its ``n_init``
default from 10 to ``'auto'`` in 1.4): raw, unscaled coefficient space; ``n_init=10`` as in
scikit-learn before 1.4 (the paper is from 2021), k-means++ initialisation, Lloyd iterations, the
default ``max_iter`` and ``tol``, and an explicit ``random_state``. Measured with ``merge``
itself along the paper's schedule from 12,288 N(0, 0.1) rules, on one thread of a busy 2-core
machine: → 6,144 31 s (k-means++ seeding is 2.3 s of each of the 10 runs; Lloyd then needs 5
iterations), → 3,072 8 s, → 1,536 2 s, → 768 0.7 s, → 384 0.2 s; 43 s per run, negligible next
to the 200 generations between merges, so no faster settings (``init="random"``, a lower
``n_init``).

K-Means runs on one thread: scikit-learn sums its thread-local partial centres in whatever order
the threads finish, so with 2 threads the centres differed from 1 thread in the last bit
(5.6e-17), which would make a merge depend on the machine's core count. One thread cost nothing
measurable (12,288 → 6,144: 33 s on 1 thread, 40 s on 2, on the same busy machine).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from threadpoolctl import threadpool_limits

from antmorph.errors import ConfigError
from antmorph.policies.rules import ASSIGNMENT_DTYPE

KMEANS_SETTINGS: dict[str, Any] = {"n_init": 10, "init": "k-means++", "algorithm": "lloyd"}
"""Passed to ``sklearn.cluster.KMeans`` at every merge (recorded with each merge event)."""


@dataclass(frozen=True)
class MergeResult:
    """The reduced rule set and what K-Means found."""

    rules: np.ndarray
    """``(n_rules, width)``: the cluster centres, the new rule table."""
    assignment: np.ndarray
    """Connection → new rule: ``labels[old assignment]``."""
    labels: np.ndarray
    """Old rule → new rule."""
    inertia: float
    """Sum of squared distances of the old rules to their centre."""
    n_iter: int
    """Lloyd iterations of the best of the ``n_init`` runs."""

    @property
    def n_rules(self) -> int:
        return self.rules.shape[0]

    @property
    def rules_per_cluster(self) -> np.ndarray:
        """How many old rules each new rule replaces."""
        return np.bincount(self.labels, minlength=self.n_rules)

    @property
    def connections_per_rule(self) -> np.ndarray:
        """How many connections follow each new rule."""
        return np.bincount(self.assignment, minlength=self.n_rules)


def merge(rules: np.ndarray, assignment: np.ndarray, n_rules: int, seed: int) -> MergeResult:
    """Cluster the rule table ``(current, width)`` into ``n_rules`` rules, 1 <= n_rules < current.

    ``seed`` is scikit-learn's ``random_state`` (an int in [0, 2**32)); the same inputs and seed
    give the same result.
    """
    table = np.asarray(rules, dtype=np.float64)
    if table.ndim != 2:
        raise ValueError(f"the rule table must be 2-D (rules x parameters), got {table.shape}")
    current = table.shape[0]
    if isinstance(n_rules, bool) or not isinstance(n_rules, (int, np.integer)):
        raise ConfigError(f"the target rule count must be an integer, got {n_rules!r}")
    if not 1 <= n_rules < current:
        raise ConfigError(
            f"a merge must reduce the rule count: target must be in [1, {current - 1}] "
            f"for {current} rules, got {n_rules}"
        )
    if not np.isfinite(table).all():
        raise ConfigError("the rule table holds NaN or infinite values")
    old_assignment = np.asarray(assignment)
    if old_assignment.size and (old_assignment.min() < 0 or old_assignment.max() >= current):
        raise ValueError(f"the assignment refers to rules outside [0, {current})")
    from sklearn.cluster import KMeans  # here, not at import: scikit-learn takes seconds to load,
    # and every command (and every worker) imports this module, most never to merge

    with threadpool_limits(limits=1):
        kmeans = KMeans(n_clusters=int(n_rules), random_state=seed, **KMEANS_SETTINGS).fit(table)
    labels = kmeans.labels_.astype(ASSIGNMENT_DTYPE)
    return MergeResult(
        rules=kmeans.cluster_centers_,
        assignment=labels[old_assignment],
        labels=labels,
        inertia=float(kmeans.inertia_),
        n_iter=int(kmeans.n_iter_),
    )
