"""The Gymnasium environment's id, registered without importing Gymnasium.

Gymnasium 1.x has no plugin entry points: an environment exists for ``gymnasium.make`` only once
some code has called ``gymnasium.register``. Doing that in ``import antmorph`` would import
Gymnasium (0.1–0.3 s, and numpy with it) for the command line and every user who never touches
it. So ``register_on_gymnasium_import`` registers at once if Gymnasium is imported already, and
otherwise puts a one-shot finder on ``sys.meta_path``: it lets the other finders find
``gymnasium``, wraps the loader's ``exec_module``, registers when the top-level module has
finished executing, and then takes itself off ``sys.meta_path``. Either import order works, and
without Gymnasium installed nothing happens. Standard library only (floor 0).
"""

from __future__ import annotations

import sys
from collections.abc import Sequence
from importlib.machinery import ModuleSpec
from types import ModuleType

ENV_ID = "antmorph/AntBullet-v0"

ENTRY_POINT = "antmorph.env.gym:AntBulletEnv"

MAX_EPISODE_STEPS = 1000
"""gym's TimeLimit for pybullet's AntBulletEnv-v0 (``antmorph.env.MAX_STEPS``)."""

_GYMNASIUM = "gymnasium"


def register() -> None:
    """Register ``ENV_ID`` with Gymnasium (imports it) unless it is registered already."""
    import gymnasium

    if ENV_ID not in gymnasium.registry:
        gymnasium.register(id=ENV_ID, entry_point=ENTRY_POINT, max_episode_steps=MAX_EPISODE_STEPS)


def register_on_gymnasium_import() -> None:
    """Register ``ENV_ID`` with Gymnasium now if it is imported, else as soon as it is."""
    if _GYMNASIUM in sys.modules:
        register()
    elif not any(isinstance(finder, _RegisterAfterImport) for finder in sys.meta_path):
        sys.meta_path.insert(0, _RegisterAfterImport())


class _RegisterAfterImport:
    """A meta path finder that finds nothing itself: it hands ``gymnasium``'s spec, found by the
    finders after it, back with ``register`` run after the module's code."""

    def find_spec(
        self, name: str, path: Sequence[str] | None = None, target: ModuleType | None = None
    ) -> ModuleSpec | None:
        if name != _GYMNASIUM:
            return None
        for finder in sys.meta_path[sys.meta_path.index(self) + 1 :]:
            find = getattr(finder, "find_spec", None)
            spec: ModuleSpec | None = None if find is None else find(name, path, target)
            if spec is not None:
                break
        else:
            return None  # not installed: the import fails as it would without us
        loader = spec.loader
        if loader is None or not hasattr(loader, "exec_module"):
            return spec
        exec_module = loader.exec_module

        def exec_then_register(module: ModuleType) -> None:
            exec_module(module)
            if module.__name__ != _GYMNASIUM:
                return  # a loader shared with its submodules (a zip archive's)
            del loader.exec_module  # the loader's own method again
            if self in sys.meta_path:
                sys.meta_path.remove(self)
            register()

        # this module's loader object only (an instance attribute over its class's method)
        loader.exec_module = exec_then_register  # type: ignore[method-assign]
        return spec
