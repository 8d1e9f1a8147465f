"""Networks the ES evolves: static MLPs and Hebbian networks with shared rules, and K-Means merges.

``PolicySpec`` describes a network (small, picklable); ``build_policy(spec)`` gives the ``Policy`` a
rollout drives; ``merge`` reduces a rule table; ``analysis`` tells which rules matter. Each kind
of network is a ``RuleKind`` record (``kinds``), registered beside its class in ``network``.
"""

from antmorph.policies.analysis import DeltaRecorder, rule_usage, top_rules
from antmorph.policies.kinds import RULE_KINDS, RuleKind, rule_kind
from antmorph.policies.layout import Layout
from antmorph.policies.merge import KMEANS_SETTINGS, MergeResult, merge
from antmorph.policies.network import HebbianPolicy, Policy, StaticPolicy, build_policy
from antmorph.policies.rules import ABC_COLUMNS, ABCD_COLUMNS
from antmorph.policies.spec import PolicySpec

__all__ = [
    "ABCD_COLUMNS",
    "ABC_COLUMNS",
    "KMEANS_SETTINGS",
    "DeltaRecorder",
    "HebbianPolicy",
    "Layout",
    "MergeResult",
    "Policy",
    "PolicySpec",
    "RULE_KINDS",
    "RuleKind",
    "StaticPolicy",
    "build_policy",
    "merge",
    "rule_kind",
    "rule_usage",
    "top_rules",
]
