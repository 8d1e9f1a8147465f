"""Studies: the paper's whole experiment (or a smaller one) as one stored, resumable plan.

``plan`` turns models × seeds × a scale into tasks (runs, branches from merges, evaluations, the
report) with their dependencies and exact configs; :mod:`antmorph.store.studies` stores them and
lets any number of processes claim ready ones; ``runner`` executes them; ``cost`` estimates what
a study will take before it starts; ``scales`` says what ``paper``, ``medium`` and ``quick`` are.
See docs/study.md.
"""

from antmorph.study.plan import Plan, PlannedTask, build_plan
from antmorph.study.scales import SCALES, Scale, get_scale

__all__ = ["SCALES", "Plan", "PlannedTask", "Scale", "build_plan", "get_scale"]
