"""Rule tables and assignments: which Hebbian rule each connection follows.

A rule table is ``(n_rules, width)``, one rule per row. Column order (fixed everywhere, genome
included, which is the table flattened row by row):

- ABCD rule, width 5: ``[A, B, C, D, η]`` for ``Δw = η·(A·o_i·o_j + B·o_i + C·o_j + D)``.
  (HML stores ``[A, B, C, η, D]`` and PALM ``[η, A, B, C, D]``; swap columns to load theirs.)
- ABC rule, width 3: ``[A, B, C]`` for ``Δw = A·o_i·o_j + B·o_i + C·o_j``.
- Reward-modulated ABCD rule, width 5: the ABCD columns, for
  ``Δw = m(t)·η·(A·o_i·o_j + B·o_i + C·o_j + D)``; the modulation ``m(t)`` is the network's,
  from the step's reward, not a rule's (``network.ModulatedPolicy``, docs/models.md).
- Recurrent network: ABCD rules, width 5, on its recurrent connections as on the feed-forward
  ones (``layout.Layout`` with ``recurrent=True``).

Which columns a kind's rules have is its record's (``kinds.RuleKind.columns``, registered with
its network in ``network.py``); a rule's width is their number.

An assignment is an int32 array with one rule index per connection, in the connection order of
``layout.Layout``.
"""

from __future__ import annotations

import numpy as np

from antmorph.errors import ConfigError

ABCD_COLUMNS = ("A", "B", "C", "D", "eta")
ABC_COLUMNS = ("A", "B", "C")
MODULATED_COLUMNS = ABCD_COLUMNS
"""The reward-modulated rule is ABCD with η; the modulation is the network's, not evolved."""

ASSIGNMENT_DTYPE = np.int32


def one_rule_per_connection(n_connections: int) -> np.ndarray:
    """Connection ``k`` follows rule ``k`` (HML's αABCD: 12,288 rules for the paper's network)."""
    return np.arange(n_connections, dtype=ASSIGNMENT_DTYPE)


def random_assignment(
    n_connections: int, n_rules: int, rng: np.random.Generator | int
) -> np.ndarray:
    """Each connection follows a rule drawn uniformly at random (the paper's "500 rules from
    start"; PALM's ``random_shared_population``). ``rng`` is a Generator or a seed for one."""
    if not 1 <= n_rules <= n_connections:
        raise ConfigError(f"n_rules must be in [1, {n_connections}], got {n_rules}")
    return np.random.default_rng(rng).integers(
        0, n_rules, size=n_connections, dtype=ASSIGNMENT_DTYPE
    )


def checked_assignment(assignment: np.ndarray, n_connections: int, n_rules: int) -> np.ndarray:
    """A read-only int32 copy of ``assignment``, or a ValueError saying what is wrong with it."""
    values = np.asarray(assignment)
    if values.shape != (n_connections,):
        raise ConfigError(
            f"the assignment needs one rule index per connection, shape ({n_connections},), "
            f"got {values.shape}"
        )
    if not np.issubdtype(values.dtype, np.integer):
        raise ConfigError(f"the assignment must hold integers, got {values.dtype}")
    if values.size and (values.min() < 0 or values.max() >= n_rules):
        raise ConfigError(
            f"rule indices must lie in [0, {n_rules}), got [{values.min()}, {values.max()}]"
        )
    checked = values.astype(ASSIGNMENT_DTYPE, copy=True)
    checked.flags.writeable = False
    return checked


def rule_table(params: np.ndarray, n_rules: int, width: int) -> np.ndarray:
    """The ``(n_rules, width)`` view of a flat genome (or a table of that shape, unchanged)."""
    values = np.asarray(params, dtype=np.float64)
    if values.size != n_rules * width:
        raise ConfigError(
            f"expected {n_rules} rules x {width} parameters = {n_rules * width} values, "
            f"got {values.size}"
        )
    return values.reshape(n_rules, width)
