"""What an optimizer is: the one interface every optimizer of a run implements.

evosax's layout: one class per algorithm behind one interface, each registered by name in one
line (:mod:`antmorph.evolution.optimizers`), and everything else (the config's check, the
training loop, a checkpoint's decoding, ``verify``, ``db check``, ``study plan``) asks the
registry, never a list of its own. An optimizer is a frozen value of a seed and its settings,
over a state passed in and returned, whose bytes are the checkpoint:

- ``init`` (generation 0), ``ask`` (every candidate, popsize × n), ``tell`` (the next state
  from every candidate's fitness, higher is better, a non-finite one ranked last), ``resize``
  (go on from the merged rule table at a merge);
- ``travel``: how the generation's candidates reach the workers, :class:`Seeded` (a payload a
  worker rebuilds any candidate from, shipped once per chunk: OpenES) or :class:`Rows` (the
  master samples them and each row travels once: CMA-ES);
- its state's class (:class:`State`): ``to_bytes``, ``from_bytes``, ``mean_of`` (the genome,
  without decoding the rest) and its ``FORMAT`` (:class:`antmorph.state_formats.StateFormat`:
  the header the store measures it by).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, ClassVar, NamedTuple, Protocol

import numpy as np

from antmorph.state_formats import StateFormat


class State(Protocol):
    """An optimizer's state: a value, its bytes the checkpoint."""

    FORMAT: ClassVar[StateFormat]
    label: ClassVar[str]  # what ``verify`` calls it: "ES state"
    __dataclass_fields__: ClassVar[dict[str, Any]]  # a dataclass: ``dataclasses.replace`` works

    # read-only: a state is a value (a frozen dataclass)
    @property
    def mean(self) -> np.ndarray: ...  # the policy's genome
    @property
    def sigma(self) -> float: ...  # what a generation records as its σ
    @property
    def learning_rate(self) -> float: ...  # ... and as its lr
    @property
    def generation(self) -> int: ...  # generations told so far

    def to_bytes(self) -> bytes: ...

    @classmethod
    def from_bytes(cls, data: bytes) -> State: ...

    @classmethod
    def mean_of(cls, data: bytes) -> np.ndarray: ...

    def parts(self) -> dict[str, Any]:
        """Its parts by name, in the order ``verify`` reports the first that differs."""
        ...


class Told(NamedTuple):
    state: Any  # the optimizer's State after the update
    nonfinite: int  # individuals whose fitness was NaN or ±inf


@dataclass(frozen=True)
class Rows:
    """Candidates the master sampled (CMA-ES's depend on its covariance, not on a seed alone):
    each row travels once, with the chunk it is in."""

    seed: int
    generation: int
    rows: np.ndarray  # (popsize × n)


class Seeded(Protocol):
    """Candidates a worker rebuilds alone from a payload shipped once per chunk: only what
    changes every generation travels, and the (pop × n) matrix never exists."""

    @property
    def seed(self) -> int: ...
    @property
    def generation(self) -> int: ...
    @property
    def popsize(self) -> int: ...
    @property
    def n_params(self) -> int: ...

    def candidate(self, index: int, out: np.ndarray) -> np.ndarray:
        """Candidate ``index`` in ``out`` (float64, ``n_params``), bit-identical to row
        ``index`` of the optimizer's ``ask``."""
        ...


Travel = Rows | Seeded


class Optimizer(Protocol):
    """One optimizer: what the registry knows of it, and its five calls."""

    name: ClassVar[str]  # the config's ``optimizer=``
    title: ClassVar[str]  # in words: "CMA-ES"
    description: ClassVar[str]  # what ``antmorph show`` and ``presets`` say of it
    state_type: ClassVar[type[State]]
    settings_type: ClassVar[type]
    reads: ClassVar[tuple[str, ...]]  # the ES settings (flat names) its settings take
    refuses: ClassVar[Mapping[str, str]]  # ES settings it ignores that must stay at default

    def __init__(self, seed: int, settings: Any) -> None: ...

    @property
    def seed(self) -> int: ...
    @property
    def settings(self) -> Any: ...  # a settings_type

    @property
    def popsize(self) -> int: ...

    def init(
        self, n_params: int | None = None, *, init_std: float = 0.0, mean: np.ndarray | None = None
    ) -> State: ...

    def ask(self, state: Any) -> np.ndarray: ...

    def tell(self, state: Any, fitness: np.ndarray) -> Told: ...

    def resize(self, state: Any, mean: np.ndarray, *, fresh: bool = False) -> State: ...

    def travel(self, state: Any) -> Travel: ...
