"""Separable CMA-ES through pycma (``optimizer=sepcma``): a diagonal covariance at every size.

Source: Ros & Hansen 2008, *A Simple Modification in CMA-ES Achieving Linear Time and Space
Complexity*; pycma's ``CMA_diagonal=True``, with pycma's learning rates for it. Where CMA-ES
(``optimizer=cma``, cma_es.py) keeps a full covariance up to 2,000 parameters, this one adapts
the coordinates' variances alone from the first generation: linear in time and memory, the state
a few vectors at any parameter count.

It is cma_es.py's optimizer with one choice changed, so everything else is cma_es.py's: the
state as a value (pycma's variables copied out and back), draws from the run's seed, a
non-finite fitness ranked last, one BLAS thread, a merge's restart. Its state is laid out as
CMA-ES's under its own magic (``AMSC``), so that a checkpoint says which optimizer wrote it.

It is also the example of a new optimizer added through the registry alone: a class with the
interface's attributes (:class:`antmorph.evolution.optimizer.Optimizer`) and its own settings,
and one line in :mod:`antmorph.evolution.optimizers`; nothing else in the package names it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

from antmorph.evolution.cma_es import CMAES, CMAState
from antmorph.evolution.optimizer import State
from antmorph.state_formats import StateFormat, cma_like


@dataclass(frozen=True)
class SepCMASettings:
    """What a run chooses of separable CMA-ES: its ``RunConfig``'s ``popsize`` and
    ``sigma_init``."""

    popsize: int = 500
    sigma_init: float = 0.1


@dataclass(frozen=True, eq=False)
class SepCMAState(CMAState):
    """CMA-ES's state (``diagonal`` always true) under its own magic."""

    FORMAT: ClassVar[StateFormat] = cma_like("a sep-CMA-ES state", b"AMSC")
    label: ClassVar[str] = "sep-CMA-ES state"


@dataclass(frozen=True)
class SepCMAES(CMAES):
    """The algorithm: a seed and a run's settings; diagonal whatever the parameter count."""

    name: ClassVar[str] = "sepcma"
    title: ClassVar[str] = "sep-CMA-ES"
    description: ClassVar[str] = (
        "separable CMA-ES through pycma, a diagonal covariance at every size (evolution/"
        "sepcma.py); uses popsize and sigma_init, not the σ and learning-rate schedules"
    )
    state_type: ClassVar[type[State]] = SepCMAState
    settings_type: ClassVar[type] = SepCMASettings

    settings: SepCMASettings = SepCMASettings()  # type: ignore[assignment]

    def _diagonal(self, n_params: int) -> bool:
        return True
