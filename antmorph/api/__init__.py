"""The library face of antmorph: open a database, load a policy, score a policy from elsewhere,
train, branch and evaluate runs (``antmorph.open(..., write=True)``).

``antmorph.open`` (:mod:`antmorph.api.client`), ``antmorph.evaluate_policy``
(:mod:`antmorph.api.scoring`) and ``antmorph.presets`` (:mod:`antmorph.api.preset_table`) are
re-exported by the package itself; docs/api.md walks through
them. This floor calls the same library functions as the command line, which only prints.
"""

from antmorph.api.client import Client, RunDetails, open
from antmorph.api.preset_table import presets
from antmorph.api.scoring import ExternalScore, evaluate_policy

__all__ = ["Client", "ExternalScore", "RunDetails", "evaluate_policy", "open", "presets"]
