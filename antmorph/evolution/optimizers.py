"""The optimizers by name: one line each, and every lookup derived from them.

An optimizer is one class behind one interface (:class:`antmorph.evolution.optimizer.Optimizer`);
:data:`OPTIMIZERS` holds them by their ``name``, the config's ``optimizer=``. From it come the
config's choices and its checks (:func:`problems`), the optimizer a run gets (:func:`build`), a
checkpoint's decoding by its first bytes (:func:`decode_state`, :func:`genome`), the optimizer a
state belongs to (:func:`name_of`), the store's state checks (each state's format is registered
with :mod:`antmorph.state_formats`), ``verify``'s comparison and ``study plan``'s timing.
"""

from __future__ import annotations

import numpy as np

from antmorph.errors import ConfigError
from antmorph.evolution.cma_es import CMAES
from antmorph.evolution.es import ESSettings, OpenES
from antmorph.evolution.optimizer import Optimizer, State
from antmorph.evolution.sepcma import SepCMAES
from antmorph.state_formats import format_of, register_format
from antmorph.text import shown

OPTIMIZERS: dict[str, type[Optimizer]] = {}
"""Every optimizer by name, in the order they were registered (OpenES, the default, first)."""


def register(optimizer: type[Optimizer]) -> type[Optimizer]:
    """Make ``optimizer`` a choice of ``optimizer=`` and its state a checkpoint's (also as a class
    decorator). A name and a state magic belong to one optimizer."""
    name, state_format = optimizer.name, optimizer.state_type.FORMAT
    taken = [o.name for o in OPTIMIZERS.values() if o.state_type.FORMAT.magic == state_format.magic]
    if name in OPTIMIZERS and OPTIMIZERS[name] is not optimizer:
        raise ValueError(f"an optimizer named {name!r} is registered already")
    if taken and taken != [name]:
        raise ValueError(f"state magic {state_format.magic!r} is optimizer {taken[0]}'s already")
    register_format(state_format)
    OPTIMIZERS[name] = optimizer
    return optimizer


register(OpenES)
register(CMAES)
register(SepCMAES)


def named(name: str) -> type[Optimizer]:
    """The optimizer registered as ``name``; ValueError naming the choices."""
    if name not in OPTIMIZERS:
        raise ConfigError(f"unknown optimizer {shown(name)}; optimizers: {', '.join(OPTIMIZERS)}")
    return OPTIMIZERS[name]


def build(name: str, seed: int, es: ESSettings) -> Optimizer:
    """The optimizer ``name`` with a seed and its settings taken from a config's ES settings."""
    optimizer = named(name)
    settings = optimizer.settings_type(**{key: getattr(es, key) for key in optimizer.reads})
    return optimizer(seed, settings)


def problems(name: str, es: ESSettings) -> list[tuple[bool, str]]:
    """(whether it holds, what to say if not) for a config's optimizer: a known one, and no ES
    setting it would silently ignore set to other than its default."""
    if name not in OPTIMIZERS:
        return [(False, f"unknown optimizer {shown(name)}; optimizers: {', '.join(OPTIMIZERS)}")]
    default = ESSettings()
    return [
        (
            getattr(es, setting) == getattr(default, setting),
            f"{setting} ({why}) must be {getattr(default, setting):g} with optimizer={name}, "
            f"got {shown(getattr(es, setting))}",
        )
        for setting, why in OPTIMIZERS[name].refuses.items()
    ]


def state_type(data: bytes) -> type[State]:
    """The state class a checkpoint's first bytes name; ValueError for bytes of none."""
    found = format_of(data)
    for optimizer in OPTIMIZERS.values():
        if found is not None and found == optimizer.state_type.FORMAT:
            return optimizer.state_type
    raise ConfigError(f"not an optimizer state: it begins {bytes(data[:4])!r}")


def decode_state(data: bytes) -> State:
    """A checkpoint's state, whichever optimizer wrote it."""
    return state_type(data).from_bytes(data)


def genome(data: bytes) -> np.ndarray:
    """A checkpoint state's mean, without decoding the rest (a CMA-ES covariance: 59 MB at
    1,920 parameters)."""
    return state_type(data).mean_of(data)


def name_of(state: State) -> str:
    """The optimizer a state belongs to."""
    for optimizer in OPTIMIZERS.values():
        if type(state) is optimizer.state_type:
            return optimizer.name
    raise ValueError(f"{type(state).__name__} is no registered optimizer's state")
