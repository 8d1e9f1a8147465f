"""Train PPO (Stable-Baselines3) on antmorph's AntBullet port and score it beside Table 1.

    pip install stable-baselines3
    python examples/sb3_ppo.py --timesteps 1000000 --protocol quick --db antmorph.db
    antmorph report --protocol quick --db antmorph.db     # a row "ppo-sb3 (external)"

PPO trains on the standard body through the Gymnasium environment ``antmorph/AntBullet-v0``
(registered by ``import antmorph``), with AntBulletEnv-v0's reward and time limit. The trained
policy then plays the protocol's episodes through :func:`antmorph.evaluate_policy`: the same
bodies, episode seeds and lengths as ``antmorph evaluate`` gives a run of the same seed, stored
as the external model NAME (one Table 1 row; each ``--seed`` is one run of it). The paper quotes
PPO at about 3,100 on AntBullet after far more steps than the default here.

Not run by the test suite (it needs PyTorch); tests/test_api.py checks the same mechanism with a
fixed linear map. Run by hand on 2026-12-17 with torch 2.13.0 (CPU) and stable-baselines3, for
2,048 timesteps on a 3-body protocol: it trained, stored `ppo-sb3-s0` and `antmorph report`
showed the row `ppo-sb3 (external)` (original score 9.8: that little PPO does not walk yet).
"""

from __future__ import annotations

import argparse

import gymnasium
import numpy as np

import antmorph


class Deterministic:
    """The PPO policy's mean action, as an antmorph policy: ``act(observation) -> action``."""

    def __init__(self, model) -> None:
        self.model = model

    def act(self, observation: np.ndarray) -> np.ndarray:
        action, _ = self.model.predict(observation, deterministic=True)
        return np.asarray(action, dtype=np.float64)


def main() -> None:
    from stable_baselines3 import PPO

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--timesteps", type=int, default=1_000_000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--protocol", default="quick", help="quick, paper or a stored one")
    parser.add_argument("--db", default="antmorph.db")
    parser.add_argument("--name", default="ppo-sb3")
    args = parser.parse_args()

    env = gymnasium.make(antmorph.ENV_ID, morphology="standard", max_episode_steps=1000)
    model = PPO("MlpPolicy", env, seed=args.seed, verbose=1)
    model.learn(total_timesteps=args.timesteps)
    model.save(f"{args.name}-s{args.seed}")

    score = antmorph.evaluate_policy(
        Deterministic(model), args.protocol, db=args.db, name=args.name, seed=args.seed
    )
    print(
        f"{score.run_name}: original {score.original:.1f}, novel {score.novel:.1f}, "
        f"worst body {score.worst_novel:.1f} ({score.episodes} episodes of {args.protocol})"
    )


if __name__ == "__main__":
    main()
