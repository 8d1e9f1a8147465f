"""OpenAI-ES with the arithmetic of estool's ``OpenES``, over explicit state and positional noise.

Sources: Salimans et al. 2017 (arXiv:1703.03864); hardmaru/estool ``es.py`` (``OpenES``,
``compute_centered_ranks``, ``Adam``). The layout follows
evosax's ``open_es.py``: a frozen configuration, an immutable state passed in and returned, the
seed in the signature.

Where this differs from estool (none of it changes a generation with finite fitness beyond the
last bits of a sum):

- Noise is drawn by position, not from the global ``np.random``: half-population row ``k`` of
  generation ``g`` is ``seeding.rng(seed, ES_NOISE, g, k).standard_normal(n)``. Candidates are
  laid out as estool's ε = [ε_half; −ε_half], so mirrored pairs sit at ``(k, k + pop/2)``, and
  any process can rebuild candidate ``i`` alone (:func:`candidate`).
- :meth:`OpenES.tell` regenerates the rows instead of keeping the (pop × n) matrix, and sums
  εᵀz row by row with the pair weights ``z_k − z_{k+pop/2}``: the same formula, a fixed summation
  order without BLAS, hence the same bits whatever the thread count. Each row is drawn into one
  reused buffer (``standard_normal(out=...)``, the same draws): a fresh 491 kB row per pair
  (61,440 parameters) sits at glibc's mmap threshold, and depending on what the process had
  imported, every row became an mmap or a heap trim with fresh page faults (in
  benchmarks/bench_es.py's process at pop 500: 52,688 page faults and 0.39 s of CPU per ``tell``,
  against 808 and 0.21 s with the buffer).
- Adam's ``m`` and ``v`` are float64 from the start. estool starts them as float32 zeros and they
  become float64 at the first update (g is float64), with identical values.
- Non-finite fitness (NaN, +inf, −inf) ranks below every finite fitness, among themselves in index
  order; estool's ``argsort`` would rank NaN best. :meth:`OpenES.tell` reports how many there were.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import Any, ClassVar

import numpy as np

from antmorph.errors import ConfigError
from antmorph.evolution import seeding
from antmorph.evolution.optimizer import State, Told
from antmorph.evolution.seeding import Purpose
from antmorph.state_formats import ES_FORMAT, StateFormat
from antmorph.text import MAX_COUNT, shown

INIT_MEAN_KEY = 0  # the mean is stream (INIT, 0); other initial draws take other keys of INIT


def perturbation(
    seed: int, generation: int, index: int, popsize: int, n: int, out: np.ndarray | None = None
) -> np.ndarray:
    """ε of candidate ``index``: noise row ``index mod pop/2``, negated in the second half.

    ``out`` (float64, ``n`` values), when given, receives ε and is returned: callers that draw
    many rows reuse one buffer instead of allocating a row each time.
    """
    if not 0 <= index < popsize:
        raise IndexError(f"candidate {index} outside a population of {popsize}")
    half = popsize // 2
    row = seeding.rng(seed, Purpose.ES_NOISE, generation, index % half).standard_normal(n, out=out)
    return row if index < half else np.negative(row, out=row)


def candidate(
    mean: np.ndarray,
    sigma: float,
    seed: int,
    generation: int,
    index: int,
    popsize: int,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """Candidate ``index`` of a generation, bit-identical to row ``index`` of :meth:`OpenES.ask`.

    ``mean + σ·ε``, computed in ``out`` (float64, like ``mean``) when given, else in a new array.
    """
    params = perturbation(seed, generation, index, popsize, mean.size, out=out)
    params *= sigma  # σ·ε and then mean + σ·ε, in place: the same bits as the expression
    params += mean
    return params


def centered_ranks(fitness: np.ndarray) -> tuple[np.ndarray, int]:
    """estool's centred ranks (float32 in [−0.5, 0.5], ties in argsort order), non-finite values
    ranked lowest in index order; returns the ranks and the number of non-finite values."""
    finite = np.isfinite(fitness)
    (kept,) = np.nonzero(finite)
    order = np.concatenate([np.flatnonzero(~finite), kept[fitness[kept].argsort()]])
    ranks = np.empty(fitness.size, dtype=int)
    ranks[order] = np.arange(fitness.size)
    y = ranks.astype(np.float32)
    y /= fitness.size - 1
    y -= 0.5
    return y, int(fitness.size - kept.size)


@dataclass(frozen=True, eq=False)
class ESState:
    """Everything that changes from one generation to the next; ``mean``, ``m``, ``v`` float64."""

    mean: np.ndarray
    m: np.ndarray  # Adam's first moment
    v: np.ndarray  # Adam's second moment
    t: int  # Adam's update count (its bias correction)
    sigma: float
    learning_rate: float
    generation: int

    FORMAT: ClassVar[StateFormat] = ES_FORMAT  # header, then mean, m, v as float64
    label: ClassVar[str] = "ES state"

    def to_bytes(self) -> bytes:
        """A compact, deterministic encoding (header + three little-endian float64 buffers)."""
        f = self.FORMAT
        head = f.magic, f.version, self.mean.size, self.t, self.generation, self.sigma
        header = f.header.pack(*head, self.learning_rate)
        return header + b"".join(a.astype("<f8").tobytes() for a in (self.mean, self.m, self.v))

    @classmethod
    def from_bytes(cls, data: bytes) -> ESState:
        head = cls.FORMAT.fields(data)
        _, _, n, t, generation, sigma, lr = head
        if len(data) != cls.FORMAT.size(head):
            raise ConfigError(f"ES state of {len(data)} bytes, expected {3 * 8 * n} after header")
        offset = cls.FORMAT.header.size
        mean, m, v = np.frombuffer(data, "<f8", offset=offset).astype(float).reshape(3, n)
        return cls(mean, m, v, t, sigma, lr, generation)

    @classmethod
    def mean_of(cls, data: bytes) -> np.ndarray:
        """The mean alone (the policy's genome)."""
        return cls.from_bytes(data).mean

    def parts(self) -> dict[str, Any]:
        """Its parts in the order ``verify`` reports a difference: counters and step sizes, the
        mean, Adam's moments."""
        names = ("generation", "t", "sigma", "learning_rate", "mean", "m", "v")
        return {name: getattr(self, name) for name in names}


@dataclass(frozen=True)
class ESSettings:
    """What a run chooses of OpenAI-ES: the population and the schedules of σ and the learning
    rate, with the paper's values (Pedersen & Risi 2021) as defaults. One value, kept inside a
    run's ``RunConfig`` (:mod:`antmorph.evolution.config`), which stores these fields flat.

    Validated here, once: a step size and a learning rate above 0, decays that shrink them (a
    factor in (0, 1]) to a limit between 0 and the start, no negative weight decay, and an even
    population (mirrored pairs).
    """

    popsize: int = 500
    sigma_init: float = 0.1
    sigma_decay: float = 0.999
    sigma_limit: float = 0.01
    learning_rate: float = 0.1
    learning_rate_decay: float = 0.9999
    learning_rate_limit: float = 0.001
    weight_decay: float = 0.0

    def __post_init__(self) -> None:
        for ok, message in self.checks():
            if not ok:
                raise ConfigError(message)

    def checks(self) -> list[tuple[bool, str]]:
        """(whether it holds, what to say if not) for every rule, in the order they are told."""

        def finite(value: object) -> bool:
            return isinstance(value, (int, float)) and math.isfinite(value)

        def check(name: str, ok: bool, words: str) -> tuple[bool, str]:
            value = getattr(self, name)
            return finite(value) and ok, f"{name} must be {words}, got {shown(value)}"

        popsize = self.popsize
        in_range = isinstance(popsize, int) and 2 <= popsize <= MAX_COUNT
        return [
            (
                in_range,
                f"popsize must be 2 … {MAX_COUNT:,}, got {shown(popsize)}"
                + (
                    " (too large)"
                    if in_range is False and isinstance(popsize, int) and popsize > MAX_COUNT
                    else ""
                ),
            ),
            (
                not in_range or popsize % 2 == 0,
                f"popsize must be even (mirrored pairs), got {shown(popsize)}",
            ),
            check("sigma_init", self.sigma_init > 0, "> 0"),
            check("sigma_decay", 0 < self.sigma_decay <= 1, "in (0, 1]"),
            check(
                "sigma_limit",
                0 <= self.sigma_limit <= self.sigma_init,
                f"in [0, sigma_init = {self.sigma_init:g}]",
            ),
            check("learning_rate", self.learning_rate > 0, "> 0"),
            check("learning_rate_decay", 0 < self.learning_rate_decay <= 1, "in (0, 1]"),
            check(
                "learning_rate_limit",
                0 <= self.learning_rate_limit <= self.learning_rate,
                f"in [0, learning_rate = {self.learning_rate:g}]",
            ),
            check("weight_decay", self.weight_decay >= 0, ">= 0"),
        ]


@dataclass(frozen=True)
class GenerationPayload:
    """OpenES's candidates as they travel (:class:`~antmorph.evolution.optimizer.Seeded`): what
    changes every generation, shipped once per chunk; a worker rebuilds candidate ``i`` from it."""

    mean: np.ndarray
    sigma: float
    seed: int
    generation: int
    popsize: int

    @property
    def n_params(self) -> int:
        return self.mean.size

    def candidate(self, index: int, out: np.ndarray) -> np.ndarray:
        args = self.mean, self.sigma, self.seed, self.generation
        return candidate(*args, index, self.popsize, out)


@dataclass(frozen=True)
class OpenES:
    """The algorithm: a seed and a run's settings; estool's Adam constants fixed."""

    name: ClassVar[str] = "openes"
    title: ClassVar[str] = "OpenAI-ES"
    description: ClassVar[str] = "OpenAI-ES (estool's arithmetic; evolution/es.py)"
    state_type: ClassVar[type[State]] = ESState
    settings_type: ClassVar[type] = ESSettings
    reads: ClassVar[tuple[str, ...]] = tuple(f.name for f in fields(ESSettings))
    refuses: ClassVar[Mapping[str, str]] = {}

    seed: int
    settings: ESSettings = ESSettings()
    beta1: float = 0.99  # estool's Adam, not the usual 0.9
    beta2: float = 0.999
    epsilon: float = 1e-8

    @property
    def popsize(self) -> int:
        return self.settings.popsize

    def init(
        self, n_params: int | None = None, *, init_std: float = 0.0, mean: np.ndarray | None = None
    ) -> ESState:
        """Generation 0 at ``mean``, or at zeros (estool), or N(0, init_std²) (the paper: 0.1)."""
        if mean is None:
            if n_params is None:
                raise ValueError("give the number of parameters or the initial mean")
            rng = seeding.rng(self.seed, Purpose.INIT, INIT_MEAN_KEY)
            mean = rng.normal(0.0, init_std, n_params) if init_std else np.zeros(n_params)
        elif n_params is not None and np.size(mean) != n_params:
            raise ValueError(f"mean of size {np.size(mean)} given for {n_params} parameters")
        mean = np.array(mean, dtype=float).ravel()
        zeros = np.zeros_like(mean)
        settings = self.settings
        return ESState(mean, zeros, zeros.copy(), 0, settings.sigma_init, settings.learning_rate, 0)

    def ask(self, state: ESState) -> np.ndarray:
        """All candidates of the generation, (popsize × n); workers use :func:`candidate`."""
        args = state.mean, state.sigma, self.seed, state.generation
        solutions = np.empty((self.popsize, state.mean.size))
        for i in range(self.popsize):
            candidate(*args, i, self.popsize, out=solutions[i])
        return solutions

    def travel(self, state: ESState) -> GenerationPayload:
        """The mean and four numbers: workers rebuild every candidate (:func:`candidate`)."""
        return GenerationPayload(state.mean, state.sigma, self.seed, state.generation, self.popsize)

    def tell(self, state: ESState, fitness: np.ndarray) -> Told:
        """One estool update from the fitness of every candidate (higher is better)."""
        gradient, nonfinite = self.gradient(state, fitness)
        # estool's Adam on −g: bias correction folded into the step size.
        t = state.t + 1
        a = state.learning_rate * np.sqrt(1 - self.beta2**t) / (1 - self.beta1**t)
        g = -gradient
        m = self.beta1 * state.m + (1 - self.beta1) * g
        v = self.beta2 * state.v + (1 - self.beta2) * (g * g)
        step = -a * m / (np.sqrt(v) + self.epsilon)
        sigma, lr = state.sigma, state.learning_rate
        s = self.settings
        sigma = sigma * s.sigma_decay if sigma > s.sigma_limit else sigma
        lr = lr * s.learning_rate_decay if lr > s.learning_rate_limit else lr
        return Told(ESState(state.mean + step, m, v, t, sigma, lr, state.generation + 1), nonfinite)

    def gradient(self, state: ESState, fitness: np.ndarray) -> tuple[np.ndarray, int]:
        """The search gradient (uphill) whose Adam step :meth:`tell` takes: εᵀz / (pop·σ) over
        the generation's mirrored pairs, z the standardised centred ranks of ``fitness``; and the
        number of non-finite values. :meth:`tell`'s first half, public so that a generation can
        be weighed again from other episodes (benchmarks/es_signal.py)."""
        fitness = np.asarray(fitness, dtype=float)
        if fitness.shape != (self.popsize,):
            raise ValueError(f"expected {self.popsize} fitness values, got shape {fitness.shape}")
        reward, nonfinite = centered_ranks(fitness)
        if self.settings.weight_decay > 0:
            reward += -self.settings.weight_decay * self._mean_squares(state)
        z = (reward - np.mean(reward)) / np.std(reward)  # float32, as in estool
        half = self.popsize // 2
        gradient = np.zeros_like(state.mean)  # εᵀz, pair k contributing ε_k·(z_k − z_{k+half})
        row = np.empty_like(gradient)  # every pair's ε_k, then its term, in turn
        for k, weight in enumerate(z[:half].astype(float) - z[half:]):
            perturbation(self.seed, state.generation, k, self.popsize, row.size, out=row)
            row *= weight
            gradient += row
        gradient *= 1.0 / (self.popsize * state.sigma)
        return gradient, nonfinite

    def resize(self, state: ESState, mean: np.ndarray, *, fresh: bool = False) -> ESState:
        """Continue on new coordinates, e.g. the K-Means centres at a merge.

        Adam restarts (m = v = 0 and t = 0): its moments belong to coordinates that no longer
        exist, and t only counts the updates folded into them. Keeping t with zeroed moments would
        drop the bias correction and let steps overshoot: after a merge at generation 600, up to
        1.5× lr, and above 1.2× for some 650 generations (for a steady gradient). σ and lr keep
        their decayed values and schedules, since a merge re-parametrises the run rather than
        restarting it; the generation counter goes on, so noise streams never repeat.
        ``fresh=True`` is what a new estool ``OpenES`` gives: σ and lr back to ``sigma_init``
        and ``learning_rate`` as well.
        """
        restarted = self.init(mean=mean)
        if fresh:
            return replace(restarted, generation=state.generation)
        return replace(
            restarted,
            sigma=state.sigma,
            learning_rate=state.learning_rate,
            generation=state.generation,
        )

    def _mean_squares(self, state: ESState) -> np.ndarray:
        """mean(θ²) of every candidate, as estool's ``compute_weight_decay`` takes it."""
        args = state.mean, state.sigma, self.seed, state.generation
        row = np.empty_like(state.mean)
        squares = np.empty(self.popsize)
        for i in range(self.popsize):
            squares[i] = np.mean(np.square(candidate(*args, i, self.popsize, out=row), out=row))
        return squares
