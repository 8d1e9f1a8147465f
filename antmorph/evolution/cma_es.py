"""CMA-ES through pycma, over explicit state: the optimizer for the few parameters merging leaves.

Sources: Hansen 2016, *The CMA Evolution Strategy: A Tutorial* (arXiv:1604.00772); Ros & Hansen
2008 (the separable variant); pycma 4.x, ``cma.CMAEvolutionStrategy``, whose ``ask`` and ``tell``
make every draw and every update here. The layout is es.py's: a frozen configuration, an immutable
state passed in and returned, the seed in the signature.

What it takes from pycma: the whole algorithm with pycma's defaults (recombination weights,
learning rates, active CMA, σ adaptation by CSA below 300 parameters and TPA from 300), given a
population (``popsize``) and an initial step size (``sigma_init``). The covariance is full up to
:data:`FULL_COVARIANCE_LIMIT` parameters and diagonal above (pycma's ``CMA_diagonal=True``, linear
in time and memory). Measured at population 500 (benchmarks/bench_es.py --optimizers, 2 busy
cores): at 1,920 parameters a full ``ask`` + ``tell`` takes 3.9 s (an eigendecomposition of C
every generation) and stores 59 MB of state, diagonal 0.10 s; at 3,840, the next rule count up,
full takes 17.8 s and 236 MB, as long as a whole generation of episodes on 16 cores; at 61,440 C
alone would be 30 GB, and diagonal takes 5.7 s (OpenES's ``tell``: 0.015 s and 0.39 s).

Where this differs from calling pycma directly (none of it changes a number pycma computes;
tests/test_cma_es.py checks the means against an uninterrupted pycma object, ``==``):

- The state is a value (:class:`CMAState`): pycma's state variables, by attribute name
  (:data:`CARRIED`), copied out after ``tell`` and onto a fresh ``CMAEvolutionStrategy`` before
  ``ask``, so a resumed run is the run that never stopped. ``tell`` reuses the object that ``ask``
  left for the same state, or rebuilds it and asks again (the same draws). Not carried: pycma's
  bookkeeping for termination and display (best solution, fitness history, stagnation counters,
  archives, timers); antmorph runs its generations and never asks ``stop()``.
- Draws come from ``seeding.rng(seed, CMA_SAMPLES, generation)`` through pycma's ``randn`` option,
  in the order pycma asks for them, never from numpy's global RNG (``seed`` is off: pycma never
  reseeds it). The master draws the whole population, so it is the same whatever the workers.
  (pycma's TPA still draws two coordinate indices from the global RNG for an internal assertion;
  nothing it computes depends on them.)
- pycma minimises and is told −fitness, a non-finite fitness (NaN, ±inf) as +inf: it ranks
  last, as in es.py, where pycma would set a NaN to the population's median.
- ``ask`` and ``tell`` run on one BLAS thread: the eigendecomposition's bits do not depend on the
  master's core count.
- A merge restarts it (:meth:`CMAES.resize`): a fresh pycma on the merged rule table, since C and
  the evolution paths belong to coordinates that no longer exist; σ carries on (``fresh=True``:
  back to ``sigma_init``), as does the generation counter.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from contextlib import AbstractContextManager
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

import numpy as np

from antmorph.errors import ConfigError
from antmorph.evolution import seeding
from antmorph.evolution.es import OpenES
from antmorph.evolution.optimizer import Rows, State, Told
from antmorph.evolution.seeding import Purpose
from antmorph.state_formats import CMA_FORMAT, Fields, StateFormat

FULL_COVARIANCE_LIMIT = 2_000
"""Most parameters with a full covariance matrix; above it, pycma's diagonal (separable) CMA."""

CARRIED = (
    *("countiter", "countevals", "sigma0", "_sigma_old", "_sigma_rescaled_by"),
    *("mean_old", "mean_old_old", "pc", "pc2", "pc_neg", "pop_injection_directions"),
    "_indices_of_selective_mirrors",
    *("sigma_vec.scaling", "sigma_vec.is_identity", "sigma_vec.dim"),
    *("sm.C", "sm.B", "sm.D", "sm.count_tell", "sm.last_update", "sm.count_eigen"),
    *("adapt_sigma.ps", "adapt_sigma.s", "adapt_sigma.delta", "adapt_sigma._ps_updated_iteration"),
    "sp.weights",  # pycma finalises the negative weights again at the first tell (last bits)
)
"""pycma's state variables (besides the mean and σ), each carried where the strategy has it."""


@dataclass(frozen=True, eq=False)
class CMAState:
    """The distribution and pycma's state variables by name; arrays float64."""

    mean: np.ndarray
    sigma: float
    generation: int
    diagonal: bool  # pycma's separable variant
    variables: Mapping[str, Any]  # CARRIED name → array, number or flag

    learning_rate = 1.0  # the mean's (pycma's cmean): what a generation records as its lr

    FORMAT: ClassVar[StateFormat] = CMA_FORMAT  # header, mean, JSON index, float64 values
    label: ClassVar[str] = "CMA-ES state"

    def to_bytes(self) -> bytes:
        """Header, the mean, a JSON index of the variables, their float64 values: deterministic."""
        arrays = {k: v for k, v in self.variables.items() if isinstance(v, np.ndarray)}
        scalars = {k: v for k, v in self.variables.items() if k not in arrays}
        index = {"diagonal": self.diagonal, "scalars": scalars, "arrays": _shapes(arrays)}
        text = json.dumps(index, sort_keys=True, separators=(",", ":")).encode()
        values = [a.astype("<f8").tobytes(_order(a)) for _, a in sorted(arrays.items())]
        count = sum(a.size for a in arrays.values())
        f = self.FORMAT
        head = f.magic, f.version, self.mean.size, self.generation, self.sigma
        header = f.header.pack(*head, len(text), count)
        return b"".join([header, self.mean.astype("<f8").tobytes(), text, *values])

    @classmethod
    def mean_of(cls, data: bytes) -> np.ndarray:
        """The mean alone (the policy's genome), without reading the rest."""
        n = cls._head(data)[2]
        return np.frombuffer(data, "<f8", n, cls.FORMAT.header.size).astype(float)

    @classmethod
    def from_bytes(cls, data: bytes) -> CMAState:
        _, _, n, generation, sigma, size, _ = cls._head(data)
        start = cls.FORMAT.header.size + 8 * n
        index = json.loads(data[start : start + size])
        values = np.frombuffer(data, "<f8", offset=start + size).astype(float)
        variables, at = dict(index["scalars"]), 0
        for name, shape, order in index["arrays"]:
            count = int(np.prod(shape))
            variables[name] = values[at : at + count].reshape(shape, order=order)
            at += count
        return cls(cls.mean_of(data), sigma, generation, index["diagonal"], variables)

    def parts(self) -> dict[str, Any]:
        """Its parts in the order ``verify`` reports a difference: the generation, σ, the mean,
        then pycma's variables by name."""
        head = {"generation": self.generation, "sigma": self.sigma, "mean": self.mean}
        return head | {name: self.variables[name] for name in sorted(self.variables)}

    @classmethod
    def _head(cls, data: bytes) -> Fields:
        head = cls.FORMAT.fields(data)
        if len(data) != cls.FORMAT.size(head):
            raise ConfigError(f"{cls.label} of {len(data)} bytes does not match its header")
        return head


@dataclass(frozen=True)
class CMASettings:
    """What a run chooses of CMA-ES: its ``RunConfig``'s ``popsize`` and ``sigma_init``."""

    popsize: int = 500
    sigma_init: float = 0.1
    full_covariance_limit: int = FULL_COVARIANCE_LIMIT


@dataclass(frozen=True)
class CMAES:
    """The algorithm: a seed and a run's settings."""

    name: ClassVar[str] = "cma"
    title: ClassVar[str] = "CMA-ES"
    description: ClassVar[str] = (
        f"CMA-ES through pycma, full covariance up to {FULL_COVARIANCE_LIMIT:,} parameters, "
        "diagonal above (evolution/cma_es.py); uses popsize and sigma_init, not the σ and "
        "learning-rate schedules"
    )
    state_type: ClassVar[type[State]] = CMAState
    settings_type: ClassVar[type] = CMASettings
    reads: ClassVar[tuple[str, ...]] = ("popsize", "sigma_init")
    refuses: ClassVar[Mapping[str, str]] = {"weight_decay": "OpenES's L2 penalty on the ranks"}

    seed: int
    settings: CMASettings = CMASettings()
    _asked: list[tuple[CMAState, Any, list[np.ndarray]]] = field(  # (state, pycma, X)
        default_factory=list, compare=False, repr=False
    )

    @property
    def popsize(self) -> int:
        return self.settings.popsize

    def init(
        self, n_params: int | None = None, *, init_std: float = 0.0, mean: np.ndarray | None = None
    ) -> CMAState:
        """Generation 0 at the mean OpenES would start from, σ = ``sigma_init``."""
        start = OpenES(self.seed).init(n_params, init_std=init_std, mean=mean).mean
        return self._fresh(start, self.settings.sigma_init, 0)

    def ask(self, state: CMAState) -> np.ndarray:
        """All candidates of the generation, (popsize × n), as pycma samples them."""
        return np.array(self._asked_for(state)[1])

    def travel(self, state: CMAState) -> Rows:
        """pycma's candidates, sampled here: each row travels to the worker that evaluates it."""
        return Rows(self.seed, state.generation, self.ask(state))

    def tell(self, state: CMAState, fitness: np.ndarray) -> Told:
        """pycma's update from the fitness of every candidate (higher is better)."""
        fitness = np.asarray(fitness, dtype=float)
        if fitness.shape != (self.popsize,):
            raise ValueError(f"expected {self.popsize} fitness values, got shape {fitness.shape}")
        strategy, solutions = self._asked_for(state)
        self._asked.clear()
        finite = np.isfinite(fitness)
        values = np.where(finite, -fitness, np.inf)  # pycma minimises; non-finite is worst
        with _one_thread():
            strategy.tell(solutions, values.tolist())
        told = self._state_of(strategy, state.generation + 1, state.diagonal)
        return Told(told, int(np.count_nonzero(~finite)))

    def resize(self, state: CMAState, mean: np.ndarray, *, fresh: bool = False) -> CMAState:
        """Restart on new coordinates (the K-Means centres at a merge): a new pycma at ``mean``
        with the current σ (``fresh``: ``sigma_init``); the generation counter goes on."""
        sigma = self.settings.sigma_init if fresh else state.sigma
        return self._fresh(np.array(mean, dtype=float).ravel(), sigma, state.generation)

    def _fresh(self, mean: np.ndarray, sigma: float, generation: int) -> CMAState:
        diagonal = self._diagonal(mean.size)
        strategy = self._strategy(mean, sigma, generation, diagonal)
        return self._state_of(strategy, generation, diagonal)

    def _diagonal(self, n_params: int) -> bool:
        return n_params > self.settings.full_covariance_limit

    def _state_of(self, strategy: Any, generation: int, diagonal: bool) -> CMAState:
        state_type = self.state_type
        assert issubclass(state_type, CMAState)  # a pycma optimizer's states are CMA states
        return state_type(*_carried(strategy), generation, diagonal, _variables(strategy))

    def _strategy(self, mean: np.ndarray, sigma0: float, generation: int, diagonal: bool) -> Any:
        import cma  # 2-4 s: imported by the master of a CMA run only

        options = {
            "popsize": self.popsize,
            "CMA_diagonal": diagonal,
            "randn": _Draws(self.seed, generation),
            "seed": np.nan,  # never reseed numpy's global RNG
            **{"verbose": -9, "verb_disp": 0, "verb_log": 0},
        }
        with _one_thread():
            return cma.CMAEvolutionStrategy(mean.copy(), sigma0, options)

    def _asked_for(self, state: CMAState) -> tuple[Any, list[np.ndarray]]:
        """The pycma object after ``ask`` in ``state``, and what it asked."""
        if self._asked and self._asked[0][0] is state:
            return self._asked[0][1:]
        sigma0 = state.variables["sigma0"]
        strategy = self._strategy(state.mean, sigma0, state.generation, state.diagonal)
        _restore(strategy, state)
        with _one_thread():
            solutions = strategy.ask()
        self._asked[:] = [(state, strategy, solutions)]
        return strategy, solutions


class _Draws:
    """pycma's ``randn(lam, n)`` for one generation: its own stream, drawn in call order."""

    def __init__(self, seed: int, generation: int) -> None:
        self.rng = seeding.rng(seed, Purpose.CMA_SAMPLES, generation)

    def __call__(self, *shape: int) -> np.ndarray:
        return self.rng.standard_normal(shape)


def _carried(strategy: Any) -> tuple[np.ndarray, float]:
    """pycma's mean and σ."""
    return np.array(strategy.mean, dtype=float), float(strategy.sigma)


def _variables(strategy: Any) -> dict[str, Any]:
    """The :data:`CARRIED` variables pycma has, as arrays, numbers and flags."""
    variables: dict[str, Any] = {}
    for name in CARRIED:
        owner, _, attribute = name.rpartition(".")
        holder = strategy if not owner else getattr(strategy, owner)
        if not hasattr(holder, attribute):
            continue
        value = getattr(holder, attribute)
        if isinstance(value, range):
            value = [value.start, value.stop]
        elif name == "sp.weights":
            value = np.array(list(value), dtype=float)
        elif isinstance(value, list):  # the injection directions: rows of one array
            value = np.array(value, dtype=float).reshape(len(value), strategy.N)
        elif isinstance(value, (bool, np.bool_)):
            value = bool(value)
        elif isinstance(value, (int, np.integer)):
            value = int(value)
        elif isinstance(value, (float, np.floating)):
            value = float(value)
        else:
            value = np.array(value, dtype=float, order="K")
        variables[name] = value
    return variables


def _restore(strategy: Any, state: CMAState) -> None:
    """``state`` onto a fresh pycma object of the same settings (copies: pycma works in place)."""
    for name, value in state.variables.items():
        owner, _, attribute = name.rpartition(".")
        holder = strategy if not owner else getattr(strategy, owner)
        if name == "pop_injection_directions":
            value = [row.copy() for row in value]
        elif name == "_indices_of_selective_mirrors":
            value = range(*value)
        elif name == "sp.weights":
            holder.weights[:] = value.tolist()  # the weights object stays pycma's
            continue
        elif isinstance(value, np.ndarray):
            value = value.copy(order="K")
        setattr(holder, attribute, value)
    strategy.mean = state.mean.copy()
    strategy.mean_after_tell = state.mean.copy()
    strategy.sigma = state.sigma
    strategy._updateBDfromSM(strategy.sm)
    if not hasattr(strategy, "timer"):  # made by the first ask, which this object has not seen
        from cma.utilities.utils import ElapsedWCTime

        strategy.timer = ElapsedWCTime()


def _shapes(arrays: Mapping[str, np.ndarray]) -> list[list[Any]]:
    return [[name, list(a.shape), _order(a)] for name, a in sorted(arrays.items())]


def _order(array: np.ndarray) -> Literal["C", "F"]:
    """An array's memory layout, which decides BLAS's summation order in pycma's products (the
    eigenvectors B come from LAPACK column-major): kept, so a restored pycma multiplies alike."""
    return "F" if array.flags.f_contiguous and not array.flags.c_contiguous else "C"


def _one_thread() -> AbstractContextManager[object]:
    from threadpoolctl import threadpool_limits

    limits: AbstractContextManager[object] = threadpool_limits(limits=1, user_api="blas")
    return limits
