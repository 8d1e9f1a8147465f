"""The core pipeline: how a run turns a config and a seed into stored generations.

Read it in this order (each module names the next):

- :mod:`~antmorph.evolution.config`: ``RunConfig``, one run's settings, and their validation.
- :mod:`~antmorph.evolution.presets`: the named configs (``demo``, ``static``, ``abcd``,
  ``evolve-merge``, ...).
- :mod:`~antmorph.evolution.seeding`: every random stream, keyed by what it is for.
- :mod:`~antmorph.evolution.es`: OpenAI-ES as estool writes it, its state a value.
- :mod:`~antmorph.evolution.protocols`: the rules of a training episode (burn-in, early stop,
  fitness), as the paper's base code and pybullet apply them.
- :mod:`~antmorph.evolution.episode`: one episode of one policy on one body.
- :mod:`~antmorph.evolution.generation`: one ES generation, spread over an executor.
- :mod:`~antmorph.evolution.loop`: the training loop (start, resume, branch; merges).
- :mod:`~antmorph.evolution.checkpoints`: a stored run and generation in, a ready policy out.
- :mod:`~antmorph.evolution.evaluation`: a trained policy scored on the unseen bodies.
"""
