"""What the Python API costs over the command: one small run trained by ``Client.train`` and by
`antmorph run` (click, in this process), interleaved, each into a fresh database.

Both call :func:`antmorph.evolution.loop.start`; the difference is what each adds around it
(parsing, the progress display, the Client's settings check and its ``run()`` read at the end).

    python benchmarks/bench_api.py [--repeats 5] [--generations 3] [--popsize 8] [--steps 100]

Prints the median wall time of each and ``RESULT api_over_cli=…`` (their ratio), and checks that
the two runs stored the same content.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

from click.testing import CliRunner

import antmorph
from antmorph.cli.main import main as cli


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--generations", type=int, default=3)
    parser.add_argument("--popsize", type=int, default=8)
    parser.add_argument("--steps", type=int, default=100)
    args = parser.parse_args()
    settings = {
        "generations": args.generations,
        "popsize": args.popsize,
        "episode_steps": args.steps,
        "n_rules": 16,
        "merge_at": (),
    }
    options = [
        "--generations",
        str(args.generations),
        "--popsize",
        str(args.popsize),
        "--episode-steps",
        str(args.steps),
        "--set",
        "n_rules=16",
        "--merge-at",
        "none",
        "--executor",
        "serial",
        "--quiet",
    ]
    times: dict[str, list[float]] = {"api": [], "cli": []}
    with tempfile.TemporaryDirectory() as scratch:
        for repeat in range(args.repeats + 1):  # the first round warms numba and the imports
            for way in ("api", "cli") if repeat % 2 else ("cli", "api"):
                path = Path(scratch) / f"{way}-{repeat}.db"
                started = time.perf_counter()
                if way == "api":
                    with antmorph.open(path, write=True, create=True) as db:
                        db.train("demo", name="r", executor="serial", **settings)
                else:
                    result = CliRunner().invoke(
                        cli, ["run", "--preset", "demo", *options, "--name", "r", "--db", path]
                    )
                    assert result.exit_code == 0, result.output
                if repeat:
                    times[way].append(time.perf_counter() - started)
        with (
            antmorph.open(Path(scratch) / "api-1.db") as a,
            antmorph.open(Path(scratch) / "cli-1.db") as b,
        ):
            same = a.export("r", content_only=True) == b.export("r", content_only=True)
    api, command = statistics.median(times["api"]), statistics.median(times["cli"])
    print(f"Client.train {api:.3f} s, antmorph run {command:.3f} s (median of {args.repeats})")
    print(f"RESULT api_s={api:.3f} cli_s={command:.3f} api_over_cli={api / command:.3f}")
    print(f"RESULT same_content={same}")


if __name__ == "__main__":
    main()
