"""`antmorph report`: the paper's Table 1, breakdowns, lineage and figures."""

from __future__ import annotations

from pathlib import Path

import click
from rich.console import Console

from antmorph.cli.options import db_option, open_store


@click.command()
@click.argument("run_refs", metavar="[RUN]...", nargs=-1)
@db_option
@click.option("--preset", "presets", multiple=True, help="Include every run of this preset.")
@click.option("--plots", type=click.Path(file_okay=False, path_type=Path), help="Write PNGs here.")
@click.option("--strip-steps", type=click.IntRange(min=1), default=1000, show_default=True,
              help="Episode length for the rule strip plots.")  # fmt: skip
def report(run_refs, db, presets, plots, strip_steps):
    """Table 1 for RUNs (ids or names; default: every run), per-body scores, lineage, plots.

    Branches of a merge are reported as '<N> rules' models, as in the paper. Scores come from
    each run's latest `antmorph evaluate`.
    """
    from antmorph.report.tables import breakdown_table, lineage_table, run_scores, table_one

    out = Console()
    with open_store(db) as store:
        runs = [store.get_run(int(r) if r.isdigit() else r) for r in run_refs]
        if presets or not runs:
            wanted = set(presets)
            runs += [s.run for s in store.list_runs() if not wanted or s.run.preset in wanted]
        runs = list({run.id: run for run in runs}.values())
        if not runs:
            raise ValueError(f"no runs to report in {store.location}")
        scores = [run_scores(store, run) for run in runs]
        out.print(table_one(scores))
        if any(score.per_body for score in scores):
            out.print(breakdown_table([s for s in scores if s.per_body]))
        else:
            out.print("no evaluations yet: run `antmorph evaluate RUN` for scores")
        out.print(lineage_table(store, runs))
        if plots is not None:
            for path in _figures(store, scores, plots, strip_steps):
                out.print(f"wrote {path}")


def _figures(store, scores, directory: Path, strip_steps: int) -> list[Path]:
    from antmorph.report import figures

    written = [figures.training_curves(store, scores, directory / "training_curves.png")]
    evaluated = [s for s in scores if s.per_body]
    if evaluated:
        written.append(figures.score_boxes(evaluated, directory / "novel_score_boxes.png"))
        written.append(figures.score_vs_reduction(evaluated, directory / "score_vs_reduction.png"))
    for score in scores:
        strips = _rule_deltas(store, score.run, strip_steps)
        if strips is not None:
            deltas, counts = strips
            path = directory / f"rule_strips_run{score.run.id}.png"
            title = f"Top-10 rules of {score.run.name} ({score.model}): Δw in one episode"
            written.append(figures.rule_strips(deltas, counts, title, path))
    return written


def _rule_deltas(store, run, steps: int):
    """Δw of the ten most-followed rules over one standard-body episode of the ES mean."""
    from antmorph.es import ESState
    from antmorph.experiment import spec_at
    from antmorph.policies import DeltaRecorder, rule_usage
    from antmorph.presets import RunConfig
    from antmorph.rollout import Episode

    checkpoint = store.latest_checkpoint(run.id)
    config = RunConfig.from_dict(run.config)
    if checkpoint is None or config.model != "hebbian":
        return None
    spec = spec_at(config, run.seed, checkpoint)
    episode = Episode(spec, max_steps=min(steps, config.episode_steps))
    recorder = DeltaRecorder(spec, max_steps=steps)
    episode.policy.recorder = recorder
    episode.run(ESState.from_bytes(checkpoint.state).mean, seed=run.seed, training=False)
    usage = rule_usage(spec.assignment, spec.n_rules)
    return recorder.as_dict(), {int(rule): int(usage[rule]) for rule in recorder.rules}
