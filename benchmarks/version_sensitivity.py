"""Which version changes move results, and by how much: fingerprints of small trainings compared
with those of the locked environment.

    python benchmarks/version_sensitivity.py --out locked.json            # under requirements.lock
    python benchmarks/version_sensitivity.py --compare locked.json        # under another install

The fingerprints are those of tests/test_training.py's reference runs (a Hebbian run with a K-Means
merge and a noisy static run, on both port versions; 2–3 generations), plus a short training
(the demo preset, 12 generations of 16, 200-step episodes, two merges) long enough for a
difference in the last bit to grow. Each comparison says one of:

- ``identical``: every fitness, step count, merged rule table and final ES mean bit for bit;
- ``last-ulp``: the same step counts and rule counts, fitnesses within a few units in the last
  place (reductions summed in another order);
- ``different``: a step count differs (an episode fell at another step), or fitnesses differ by
  more than rounding: the trajectories parted.

``benchmarks/version_sensitivity.sh`` runs it under the lock and under installs that differ in
one package each; docs/reproducibility.md has what it found.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from importlib import metadata
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from test_training import REFERENCE_RUNS, reference_fingerprint  # noqa: E402

from antmorph.evolution.presets import get_preset  # noqa: E402

SHORT_TRAINING = (
    get_preset("demo").replace(generations=12, popsize=16, episode_steps=200, merge_at=(4, 8)),
    5,
)
"""Long enough that a last-bit difference in the physics or the network reaches the ES mean."""
PACKAGES = ("mujoco", "numpy", "numba", "scikit-learn", "scipy")
ULP_LIMIT = 64


def fingerprints() -> dict:
    runs = {**REFERENCE_RUNS, "short-training": SHORT_TRAINING}
    with tempfile.TemporaryDirectory() as tmp:
        return {
            "versions": {name: metadata.version(name) for name in PACKAGES},
            "runs": {
                name: reference_fingerprint(config, seed, Path(tmp) / f"{name}.db")
                for name, (config, seed) in runs.items()
            },
        }


def ulps(a: np.ndarray, b: np.ndarray) -> float:
    """The largest distance between a and b in units of the last place of the larger one."""
    spacing = np.spacing(np.maximum(np.abs(a), np.abs(b)))
    return float(np.max(np.abs(a - b) / spacing)) if a.size else 0.0


def compare_run(base: dict, other: dict) -> tuple[str, str]:
    """The verdict, and what it rests on."""
    if base == other:
        return "identical", ""
    fa, fb = (np.array(x["fitness"], dtype=float) for x in (base, other))
    if fa.shape != fb.shape:
        return "different", "not the same generations"
    gap = float(np.max(np.abs(fa - fb)))
    relative = gap / float(np.max(np.abs(fa)))
    steps = int(np.sum(np.array(base["env_steps"]) != np.array(other["env_steps"])))
    if steps:
        return "different", f"{steps} generations' step counts differ, fitness up to {gap:.3g}"
    distance = ulps(fa, fb)
    reading = f"fitness up to {distance:.3g} ulp ({relative:.2g} of the largest) apart"
    return ("last-ulp" if distance <= ULP_LIMIT else "different"), reading


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, help="write this install's fingerprints here")
    parser.add_argument("--compare", type=Path, help="compare with fingerprints written by --out")
    args = parser.parse_args()
    mine = fingerprints()
    if args.out:
        args.out.write_text(json.dumps(mine, indent=1))
    if not args.compare:
        return
    base = json.loads(args.compare.read_text())
    changed = {
        k: f"{base['versions'][k]}->{v}"
        for k, v in mine["versions"].items()
        if base["versions"].get(k) != v
    }
    verdicts = {}
    for name, stored in base["runs"].items():
        verdict, reading = compare_run(stored, mine["runs"][name])
        verdicts[name] = verdict
        print(f"{name:28s} {verdict}" + (f" ({reading})" if reading else ""))
    kinds = ("identical", "last-ulp", "different")
    counts = {v: sum(1 for x in verdicts.values() if x == v) for v in kinds}
    print(
        "RESULT changed="
        + (",".join(f"{k}:{v}" for k, v in changed.items()) or "none")
        + " "
        + " ".join(f"{k.replace('-', '_')}={v}" for k, v in counts.items())
    )


if __name__ == "__main__":
    main()
