"""One episode of a policy on a body: the unit of work of every ES worker and evaluation.

The per-step order is the one of the code the paper built on (enajx/HebbianMetaLearning,
``fitness_functions.py``, the episode's inner loop):
forward with the current weights → act → physics → reward → Hebbian update of every layer from
this step's activations; the step that ends the episode gets no update. Every network is handed
the step's walk reward in that update, ``learn(r)`` with ``r`` every AntBullet term of the step
summed, in training and evaluation alike and whatever the episode's fitness sums (progress only,
on the novel bodies and under ``hml``): the reward is what the ant feels, the fitness what we
score. Only a kind that learns from reward (the reward-modulated one, ``takes_reward``) uses it;
every other network ignores it and learns as it always did. What ends a training
episode, and what its fitness sums, is the run's training protocol
(:mod:`antmorph.evolution.protocols`); the default, ``antbullet``, is AntBulletEnv-v0's own
episode, and evaluation always uses it.
"""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from antmorph.env import MAX_STEPS, REWARD_TERMS, AntPhysics, FastLoop, episode_streams, make_task
from antmorph.env.morphology import PORT_VERSION, Morphology, standard
from antmorph.errors import ConfigError
from antmorph.evolution.protocols import ANTBULLET, PROGRESS, TrainingProtocol
from antmorph.policies import PolicySpec, build_policy

FITNESS_TERMS = {"walk": slice(None), "distance": slice(1, 2)}
"""Which reward terms a task's fitness sums: all of them (walk), or progress only (distance)."""


class Network(Protocol):
    """What an episode drives: the network its spec builds (a Policy), or a policy from
    elsewhere behind the same calls (:class:`~antmorph.evolution.external.ExternalNetwork`)."""

    def set_params(self, params: np.ndarray, /) -> None: ...

    def reset(self, rng: np.random.Generator, /, training: bool) -> None: ...

    def act(self, observation: np.ndarray, /) -> np.ndarray: ...

    def learn(self, reward: float, /) -> None: ...


StepObserver = Callable[[FastLoop, np.ndarray], None]
"""Called after each control step with the loop (physics, task, step count) and the reward
terms summed so far."""


@dataclass(frozen=True)
class Outcome:
    """What one episode produced: its fitness, its length and the summed reward terms."""

    fitness: float
    steps: int
    terms: tuple[float, ...] = field(default=(0.0,) * len(REWARD_TERMS))


@dataclass
class Episode:
    """A body, a task and a network, built once and reused for many episodes.

    ``task`` decides what the fitness sums; ``protocol`` how the episode runs (burn-in, grace
    period, early stop). A protocol names its task, which the caller passes on
    (``EpisodeProblem`` does): evaluation keeps its own task per body with the default loop.
    """

    policy_spec: PolicySpec
    morphology: Morphology = field(default_factory=standard)
    task: str = "walk"
    max_steps: int = MAX_STEPS
    protocol: TrainingProtocol = ANTBULLET
    port_version: int = PORT_VERSION

    def __post_init__(self) -> None:
        burn_in = self.protocol.burn_in_steps
        if self.max_steps <= burn_in:
            after = f" after the {self.protocol.name} protocol's {burn_in} burn-in steps"
            raise ConfigError(
                f"episodes need at least one step{after if burn_in else ''}, "
                f"got max_steps={self.max_steps}"
            )
        self.loop = FastLoop(
            AntPhysics.from_morphology(self.morphology, self.port_version),
            make_task(self.task),
            self.max_steps,
        )
        self.policy: Network = build_policy(self.policy_spec)
        self._fitness_terms = FITNESS_TERMS[self.task]
        self._observation = np.zeros(self.loop.task.observation.shape)
        self._still = np.zeros(self.loop.task.action_spec(self.loop.physics).shape)

    def run(
        self,
        params: np.ndarray,
        seed: int,
        training: bool = True,
        on_step: StepObserver | None = None,
    ) -> Outcome:
        """One episode with ``params`` as the genome; ``seed`` fixes every draw in it.

        The seed is split into two independent streams: the body's initial joint angles and the
        network's initial weights (and input noise, in training episodes). ``on_step`` (for
        rendering) sees the loop after every control step, burn-in included, and the terms
        summed so far (burn-in excluded); it must not change anything, so an observed episode is
        the same episode.
        """
        body_stream, network_stream = episode_streams(seed)
        policy, loop, observation = self.policy, self.loop, self._observation
        protocol = self.protocol
        policy.set_params(params)
        policy.reset(network_stream, training=training)
        np.copyto(observation, loop.reset(body_stream))
        totals = np.zeros(len(REWARD_TERMS))
        self._burn_in(on_step, totals)
        policy_steps, negative_run = 0, 0
        while True:
            action = policy.act(observation)
            next_observation, terms, done = loop.step(action)
            totals += terms
            policy_steps += 1
            if on_step is not None:
                on_step(loop, totals)
            checked = policy_steps > protocol.fall_grace_steps
            if done and (checked or loop.steps >= loop.max_steps):
                break  # a fall once the grace period is over, or the time limit
            if checked and protocol.negative_progress_limit is not None:
                negative_run = negative_run + 1 if terms[PROGRESS] < 0.0 else 0
                if negative_run > protocol.negative_progress_limit:
                    break
            policy.learn(float(terms.sum()))  # the walk reward of this step
            np.copyto(observation, next_observation)
        return Outcome(
            fitness=float(totals[self._fitness_terms].sum()),
            steps=loop.steps,
            terms=tuple(float(t) for t in totals),
        )

    def _burn_in(self, on_step: StepObserver | None, totals: np.ndarray) -> None:
        """The protocol's zero-action steps: rewards and falls ignored (HML keeps neither).

        Without learning the network does not run, so its first action sees the observation
        of the reset, as in HML, which discards the burn-in's observations
        (``__ = env.step(action)``); with learning it acts (its action unused) and learns from
        every burn-in observation, the last of which it then acts on (a network that learns from
        reward with each burn-in step's walk reward, though the fitness ignores it).
        """
        policy, loop, observation = self.policy, self.loop, self._observation
        learn = self.protocol.learn_during_burn_in
        for _ in range(self.protocol.burn_in_steps):
            if learn:
                policy.act(observation)
            next_observation, terms, _ = loop.step(self._still)
            if on_step is not None:
                on_step(loop, totals)
            if learn:
                policy.learn(float(terms.sum()))
                np.copyto(observation, next_observation)


@dataclass(frozen=True, eq=False)
class EpisodeProblem:
    """An ES problem for the executors: fitness of a genome = one training episode."""

    policy_spec: PolicySpec
    morphology: Morphology = field(default_factory=standard)
    task: str = "walk"
    max_steps: int = MAX_STEPS
    protocol: TrainingProtocol = ANTBULLET
    port_version: int = PORT_VERSION

    @classmethod
    def of_protocol(
        cls,
        protocol: TrainingProtocol,
        policy_spec: PolicySpec,
        morphology: Morphology,
        max_steps: int,
        port_version: int = PORT_VERSION,
    ) -> EpisodeProblem:
        """The training episode of ``protocol``: its loop and the task its fitness sums."""
        return cls(policy_spec, morphology, protocol.task, max_steps, protocol, port_version)

    @property
    def key(self) -> str:
        """Identity for worker caches: changes with the rules' assignment, body, length or
        protocol."""
        spec = self.policy_spec
        digest = hashlib.sha256()
        digest.update(repr((spec.kind, spec.hidden, spec.n_rules, spec.input_noise)).encode())
        if spec.assignment is not None:
            digest.update(spec.assignment.tobytes())
        digest.update(repr((self.morphology, self.task, self.max_steps, self.protocol)).encode())
        digest.update(f"port {self.port_version}".encode())
        return digest.hexdigest()[:16]

    def build(self) -> Callable[[np.ndarray, int], Outcome]:
        """The worker-side evaluator ``evaluate(params, seed) -> Outcome``."""
        episode = Episode(
            self.policy_spec,
            self.morphology,
            self.task,
            self.max_steps,
            self.protocol,
            self.port_version,
        )

        def evaluate(params: np.ndarray, seed: int) -> Outcome:
            return episode.run(params, seed, training=True)

        return evaluate
