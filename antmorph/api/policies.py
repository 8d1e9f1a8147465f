"""What a user hands over as a policy from elsewhere, resolved and checked before any database
is touched: a ``TrainedPolicy``, a policy file, a built-in baseline, ``"module:function"`` or any
object that acts. ``antmorph.evaluate_policy`` scores it (:mod:`antmorph.api.scoring`) and
``db.replay`` plays an external run's episodes with it (:mod:`antmorph.api.replay`).
"""

from __future__ import annotations

import importlib
import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from antmorph.env.morphology import check_port_version
from antmorph.errors import ConfigError
from antmorph.evolution.baselines import PREFIX as BASELINE
from antmorph.evolution.baselines import baseline
from antmorph.evolution.external import function_identity
from antmorph.evolution.trained import TrainedPolicy, load_policy


@dataclass(frozen=True)
class ExternalPolicy:
    """A policy from elsewhere as a user passed it, resolved: the object that plays, the name of
    its row, its identity (``sha256:…``, ``function:MODULE:FUNCTION``, ``name:NAME``: see
    :mod:`antmorph.evolution.external`), where it came from, and the port it plays on (None:
    the latest)."""

    target: Any
    name: str
    identity: str
    source: str
    port_version: int | None


def resolve_policy(
    policy: Any, name: str | None, port_version: int | None = None
) -> ExternalPolicy:
    """What a user passed (a ``TrainedPolicy``, a policy file, ``"module:function"``, or any
    callable) resolved and checked, before any database is opened: a damaged file, a module
    that does not import or an unknown port is a ValueError in one line that touches nothing.
    A policy file or a ``TrainedPolicy`` plays on the port it was trained on unless
    ``port_version`` says otherwise."""
    if port_version is not None:
        if isinstance(port_version, bool) or not isinstance(port_version, int):
            raise ConfigError(f"port_version must be an integer, got {port_version!r}")
        check_port_version(port_version)
    if isinstance(policy, (str, os.PathLike)) and Path(policy).suffix == ".npz":
        path = Path(policy)
        loaded = load_policy(path)
        port = loaded.port_version if port_version is None else port_version
        return ExternalPolicy(
            loaded, name or path.stem, f"sha256:{loaded.content_hash}", str(path), port
        )
    if isinstance(policy, str) and (built_in := baseline(policy)) is not None:
        name_of = policy[len(BASELINE) :]
        return ExternalPolicy(built_in, name or name_of, policy, policy, port_version)
    if isinstance(policy, str):
        return ExternalPolicy(
            _imported(policy),
            name or policy.partition(":")[2],
            function_identity(policy),
            policy,
            port_version,
        )
    if isinstance(policy, TrainedPolicy):
        default = f"{policy.origin.get('run', 'policy')}-g{policy.origin.get('generation', 0)}"
        port = policy.port_version if port_version is None else port_version
        return ExternalPolicy(
            policy, name or default, f"sha256:{policy.content_hash}", "TrainedPolicy", port
        )
    if name is None:
        raise ConfigError("name= is needed for a policy given as a Python object: the row's label")
    return ExternalPolicy(
        policy, name, f"name:{name}", f"python:{type(policy).__qualname__}", port_version
    )


def _imported(policy: str) -> Any:
    """The function ``module:function`` names, imported from the current directory as ``python
    -m`` would; a ValueError in one line for a module that does not import or no callable."""
    module, _, attribute = policy.partition(":")
    if not module or not attribute:
        raise ConfigError(
            f"{policy!r} is neither a policy file (.npz) nor module:function, e.g. "
            "mypolicies:walker"
        )
    if os.getcwd() not in sys.path:  # as `python -m` would: modules of the current folder
        sys.path.insert(0, os.getcwd())
    try:
        target = getattr(importlib.import_module(module), attribute)
    except (ImportError, AttributeError) as error:
        raise ConfigError(f"cannot load the policy {policy!r}: {error}") from None
    except Exception as error:  # noqa: BLE001 — the module's own code failed as it loaded
        raise ConfigError(
            f"cannot load the policy {policy!r}: importing {module} raised "
            f"{type(error).__name__}: {error}"
        ) from error
    if getattr(target, "act", None) is None and not callable(target):
        raise ConfigError(
            f"the policy {policy!r} is not callable ({type(target).__name__}): give a function "
            "observation -> action, or an object with act"
        )
    return target
