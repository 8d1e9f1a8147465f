"""antmorph: evolve and merge Hebbian learning rules on a MuJoCo port of the AntBullet ant.

The library face (docs/api.md)::

    import antmorph
    db = antmorph.open("antmorph.db")          # read-only unless write=True
    db.runs()                                  # a pandas DataFrame, one row per run
    db.generations(model="abcd")               # curves in long form: groupby for mean curves
    db.replay("paper-abcd-s0", body="FL-0.35", episode=3)   # a stored episode, bit for bit
    policy = db.policy("paper-abcd-s0")        # reset(seed), act(observation)
    antmorph.evaluate_policy(my_policy, protocol="quick", db="antmorph.db", name="mine")
    mean, std = antmorph.evaluate_policy(my_policy, n_episodes=10)   # SB3-style, stores nothing
    lab = antmorph.open("antmorph.db", write=True)
    lab.train("demo", seed=1, workers=2)       # `antmorph run`; RunInterruptedError on Ctrl-C
    antmorph.presets()                         # the named models, their settings as columns

``import antmorph`` stays light: the names below load their modules on first use, and the
Gymnasium environment ``antmorph/AntBullet-v0`` is registered without importing Gymnasium
before the user does (:mod:`antmorph.registration`).
"""

from antmorph import mujoco_gl as _mujoco_gl  # noqa: F401  (first: before anything imports mujoco)
from antmorph import registration as _registration
from antmorph.version import __version__

__all__ = [
    "ENV_ID",
    "AntmorphError",
    "Client",
    "ConfigError",
    "ExternalScore",
    "RunInterruptedError",
    "TrainedPolicy",
    "__version__",
    "evaluate_policy",
    "load_policy",
    "open",
    "presets",
]

ENV_ID = _registration.ENV_ID

_LAZY = {
    "AntmorphError": "antmorph.errors",
    "ConfigError": "antmorph.errors",
    "open": "antmorph.api",
    "Client": "antmorph.api",
    "evaluate_policy": "antmorph.api",
    "ExternalScore": "antmorph.api",
    "presets": "antmorph.api",
    "RunInterruptedError": "antmorph.evolution.loop",
    "TrainedPolicy": "antmorph.evolution.trained",
    "load_policy": "antmorph.evolution.trained",
}


def __getattr__(name: str):
    """The public names, imported on first use (PEP 562) so that ``import antmorph`` stays fast."""
    if name in _LAZY:
        import importlib

        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'antmorph' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted({*globals(), *__all__})


_registration.register_on_gymnasium_import()
