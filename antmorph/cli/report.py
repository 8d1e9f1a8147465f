"""`antmorph report` (Table 1, breakdowns, lineage, figures) and `antmorph compare` (is model A
more robust than model B, and how sure are we)."""

from __future__ import annotations

import json
from itertools import combinations
from pathlib import Path

import click
from rich.console import Console

from antmorph.cli import options
from antmorph.cli.options import count, db_option, open_store, run_ref
from antmorph.text import command, plural, shown

protocol_option = options.protocol_option(
    "paper", "Evaluation protocol whose episodes fill the score columns (paper: 31 bodies × 100 "
    "episodes × 1,000 steps; quick: × 10; or any protocol `antmorph evaluate` stored).",
)  # fmt: skip
unfinished_option = click.option(
    "--include-unfinished", is_flag=True,
    help="Count runs that are not FINISHED (scored at their last checkpoint).",
)  # fmt: skip
json_option = click.option("--json", "as_json", is_flag=True, help="Print the numbers as JSON.")


@click.command()
@click.argument("run_refs", metavar="[RUN]...", nargs=-1)
@db_option
@click.option("--preset", "presets", multiple=True, help="Include every run of this preset.")
@protocol_option
@unfinished_option
@click.option("--plots", type=click.Path(file_okay=False, path_type=Path),
              help="Write the figures into this directory.")  # fmt: skip
@click.option("--format", "fmt", type=click.Choice(["png", "pdf", "svg"]), default="png",
              show_default=True, help="Figure file format (PNG at 200 dpi).")  # fmt: skip
@click.option("--strip-steps", type=count(),
              help="Episode length of the rule strip plots [default: the run's].")  # fmt: skip
@json_option
def report(run_refs, db, presets, protocol, include_unfinished, plots, fmt, strip_steps, as_json):
    """Table 1 for RUNs (ids or names; default: every run), per-body scores, lineage, plots.

    A row is a model: runs that share every setting that decides results (the config without
    name, description and seed; a branch adds its parent and merge). Only FINISHED runs whose
    evaluation under --protocol is complete count; the others are listed with the reason.
    Evaluations outside the protocol (custom bodies, short checks) appear in the per-body
    breakdown only. Under the table: the paper's comparisons where the runs exist.
    """
    from antmorph.report.scores import build_rows
    from antmorph.report.tables import (
        breakdown_table,
        comparison_lines,
        comparisons_table,
        left_out_lines,
        lineage_table,
        rows_json,
        runs_table,
        table_one,
    )

    out = Console(highlight=False)
    with open_store(db) as store, store.reading():
        chosen = _protocol(store, protocol)
        runs = _select_runs(store, run_refs, presets)
        rows = build_rows(store, runs, chosen, include_unfinished=include_unfinished)
        paper = _paper_comparisons(rows)
        written = [] if plots is None else _figures(store, rows, chosen, plots, fmt, strip_steps)
        if as_json:
            click.echo(json.dumps({
                "protocol": {"name": chosen.name, **chosen.definition},
                "rows": rows_json(rows),
                "comparisons": [c.to_json() for c in paper],
                "figures": [str(p) for p in written],
            }, indent=1))  # fmt: skip
            return
        out.print(table_one(rows, chosen))
        for line in left_out_lines(rows):
            out.print(line, markup=False)
        if any(row.used for row in rows):
            out.print(runs_table(rows))
        if paper:
            out.print(comparisons_table(paper, "The paper's comparisons (per-run scores)"))
            for line in comparison_lines(paper):
                out.print(line, markup=False)
        scores = [s for row in rows for s in (*row.used, *(s for s, _ in row.left_out))]
        evaluated = [s for s in scores if s.per_body or s.others]
        if evaluated:
            out.print(breakdown_table(evaluated, chosen))
        else:
            out.print(f"no evaluations yet: run `{command('evaluate', 'RUN')}` for scores",
                      markup=False)  # fmt: skip
        out.print(lineage_table(store, runs))
        for path in written:
            out.print(f"wrote {path}", markup=False)


@click.command()
@click.argument("refs", metavar="A B [C]...", nargs=-1, required=True)
@db_option
@protocol_option
@unfinished_option
@json_option
def compare(refs, db, protocol, include_unfinished, as_json):
    """Compare models: is A more robust than B, and how sure are we?

    Each argument is a model (a row label of `antmorph report`, or its id), a preset (all its
    runs, if they are one model) or a single run. For every pair: per-run scores side by side,
    the difference of means with a 95% bootstrap interval, a two-sided Mann–Whitney U test over
    the per-run scores and over the per-body means, and Cliff's delta. With fewer than 3 runs
    a side there is no test: it says so instead of printing a p-value that would mislead.
    """
    from antmorph.report.scores import METRICS
    from antmorph.report.statistics import compare as compare_metric
    from antmorph.report.statistics import compare_bodies
    from antmorph.report.tables import comparison_lines, comparisons_table, rows_json

    if len(refs) < 2:
        raise ValueError("compare needs at least two models, runs or presets")
    out = Console(highlight=False)
    with open_store(db) as store, store.reading():
        chosen = _protocol(store, protocol)
        from antmorph.report.scores import build_rows

        everything = [s.run for s in store.list_runs()]
        if not everything:
            raise ValueError(f"{store.location} has no runs yet: nothing to compare; start one "
                             f"with `{command('run', '--preset', 'demo')}`")  # fmt: skip
        every_row = build_rows(store, everything, chosen, include_unfinished=include_unfinished)
        rows = [_model(store, ref, every_row, chosen, include_unfinished) for ref in refs]
    for ref, row in zip(refs, rows):
        if not row.used:  # a comparison of nothing: say why, and what could be compared
            raise ValueError(_no_runs_under(ref, row, every_row, chosen))
    comparisons, bodies = [], []
    for a, b in combinations(rows, 2):
        for metric in METRICS:
            comparisons.append(
                compare_metric(metric, a.label, b.label, a.values(metric), b.values(metric),
                               what=_METRIC_WORDS[metric])  # fmt: skip
            )
        bodies.append(compare_bodies(a.label, b.label, _body_means(a), _body_means(b)))
    if as_json:
        click.echo(json.dumps({
            "protocol": {"name": chosen.name, **chosen.definition},
            "models": rows_json(rows),
            "comparisons": [c.to_json() for c in comparisons],
            "per_body": [b.to_json() for b in bodies if b is not None],
        }, indent=1))  # fmt: skip
        return
    from antmorph.report.tables import runs_table, table_one

    out.print(table_one(rows, chosen))
    out.print(runs_table(rows))
    for row in rows:
        if not row.used:
            reasons = "; ".join(f"{s.run.name}: {r}" for s, r in row.left_out) or "no runs"
            out.print(f"{row.label}: no run counts ({reasons})", markup=False)
    out.print(comparisons_table(comparisons, f"Comparisons under protocol {chosen.name}"))
    for line in comparison_lines(comparisons, bodies):
        out.print(line, markup=False)


_METRIC_WORDS = {
    "original": "original score",
    "novel": "mean novel score",
    "worst_novel": "worst-body score",
}


def _protocol(store, name: str):
    from antmorph.evolution.evaluation import resolve_protocol

    return resolve_protocol(store, name)


def _select_runs(store, run_refs, presets):
    runs = [store.get_run(_ref(r)) for r in run_refs]
    if presets or not runs:
        wanted = set(presets)
        runs += [s.run for s in store.list_runs() if not wanted or s.run.preset in wanted]
    runs = list({run.id: run for run in runs}.values())
    if not runs:
        raise ValueError(f"no runs to report in {store.location}")
    return runs


def _model(store, ref: str, rows, protocol, include_unfinished: bool):
    """A model row from a row label, a model id prefix, a preset or a run (``rows``: every
    model of the database, built once for all the arguments)."""
    from antmorph.report.scores import build_rows

    for row in rows:
        if ref in (row.label, row.identity.label) or (
            len(ref) >= 6 and row.identity.key.startswith(ref)
        ):
            return row
    of_preset = [row for row in rows if _preset_of(row) == ref]
    if len(of_preset) == 1:
        return of_preset[0]
    if len(of_preset) > 1:
        labels = "; ".join(row.label for row in of_preset)
        raise ValueError(
            f"preset {ref!r} has runs of {len(of_preset)} different models ({labels}): "
            "name one of them"
        )
    from antmorph.evolution.config import PRESETS
    from antmorph.store import UnknownRunError

    try:
        run = store.get_run(_ref(ref))
    except UnknownRunError as error:
        if ref in PRESETS:
            raise ValueError(f"preset {ref} has no runs in {store.location}; "
                             f"{_candidates(rows, protocol)}") from None  # fmt: skip
        raise UnknownRunError(f"{error} (nor a model or preset of that name); "
                              f"{_candidates(rows, protocol)}") from None  # fmt: skip
    return build_rows(store, [run], protocol, include_unfinished=include_unfinished)[0]


def _no_runs_under(ref: str, row, rows, protocol) -> str:
    """A model with no run that counts under the protocol, why, and the models that have."""
    reasons = "; ".join(f"{s.run.name}: {r}" for s, r in row.left_out[:3])
    reasons += "; …" if len(row.left_out) > 3 else ""
    return (
        f"{shown(ref)} is model {row.identity.short} ({row.label}), with 0 runs that count under "
        f"protocol {protocol.name} ({reasons or 'no runs'}); {_candidates(rows, protocol)}"
    )


def _candidates(rows, protocol, limit: int = 8) -> str:
    """The models one could compare instead: id (as `compare` takes it), label, runs."""
    counted = [row for row in rows if row.used]
    if not counted:
        return (f"no model has runs evaluated under protocol {protocol.name} yet "
                f"(`{command('evaluate', 'RUN', '--protocol', protocol.name)}`)")  # fmt: skip
    listed = ", ".join(f"{row.identity.short} ({row.label}, {plural(len(row.used), 'run')})"
                       for row in counted[:limit])  # fmt: skip
    more = f" and {len(counted) - limit} more" if len(counted) > limit else ""
    return f"models with runs under protocol {protocol.name}: {listed}{more}"


def _preset_of(row) -> str | None:
    members = row.trained or [s.run for s in row.used] or [s.run for s, _ in row.left_out]
    presets = {run.preset for run in members}
    return presets.pop() if len(presets) == 1 and row.identity.branch is None else None


def _body_means(row) -> dict[str, float]:
    """Each body's mean score across the row's runs (novel bodies only)."""
    import numpy as np

    bodies: dict[str, list[float]] = {}
    for scores in row.used:
        for body, mean in scores.per_body.items():
            if scores.reductions[body] > 0:
                bodies.setdefault(body, []).append(mean)
    return {body: float(np.mean(values)) for body, values in bodies.items()}


def _paper_comparisons(rows):
    """Every reduced rule set against αABCD, and αABCD against the static network, where
    both rows exist: the comparisons the paper's conclusions rest on."""
    from antmorph.report.statistics import compare as compare_metric

    def kind(row) -> str | None:
        config = row.identity.config
        if config.get("model") == "static" and not config.get("input_noise"):
            return "static"
        if config.get("model") == "hebbian":
            plain = config.get("n_rules") is None and not config.get("merge_at")
            return "abcd" if plain and row.identity.branch is None else "rules"
        return None

    def first(name: str):
        return next((r for r in rows if kind(r) == name and r.used), None)

    abcd, static = first("abcd"), first("static")
    pairs = [(r, abcd) for r in rows if abcd is not None and kind(r) == "rules" and r.used]
    if abcd is not None and static is not None:
        pairs.append((abcd, static))
    return [
        compare_metric(metric, a.label, b.label, a.values(metric), b.values(metric),
                       what=_METRIC_WORDS[metric])  # fmt: skip
        for a, b in pairs
        for metric in ("novel", "worst_novel")
    ]


def _figures(store, rows, protocol, directory: Path, fmt: str, strip_steps) -> list[Path]:
    """Every figure of the report, one colour per model in all of them (built once from every
    row). Filmstrips and rule strips show a model's first counted run: a model with no run
    counted under the protocol gets neither (training curves show every trained run)."""
    from antmorph.report import figures

    colour = figures.colours(rows)
    written = [
        figures.training_curves(store, rows, directory / f"training_curves.{fmt}", colour)
    ]
    under = f"{protocol.name} ({protocol.describe()})"
    if any(row.used for row in rows):
        written.append(figures.score_boxes(rows, directory / f"novel_score_boxes.{fmt}", colour,
                                           protocol=under))  # fmt: skip
        written.append(figures.score_vs_reduction(
            rows, directory / f"score_vs_reduction.{fmt}", colour, protocol=under))  # fmt: skip
    written += _filmstrips(store, rows, directory, protocol)
    for row in rows:
        if not row.used:
            continue
        run = row.used[0].run
        strips = _rule_deltas(store, run, strip_steps)
        if strips is not None:
            deltas, counts, steps, seed = strips
            path = directory / f"rule_strips_run{run.id}.{fmt}"
            title = (f"Top-10 rules of {run.name} ({row.label})\nΔw over one episode: "
                     f"standard body, episode seed {seed}, {steps} steps")  # fmt: skip
            written.append(figures.rule_strips(deltas, counts, title, path,
                                               colour[row.identity.key]))  # fmt: skip
    return written


def _filmstrips(store, rows, directory: Path, protocol) -> list[Path]:
    """Per model with a counted run, 8 frames of its first run's ES mean on the standard body
    and on the model's hardest body (the most reduced ankle of its worst leg), episode 0 as
    `evaluate` plays it under the protocol, titled with the model and the run. Without an
    OpenGL back end the report goes on without them and says why."""
    from antmorph.render import filmstrip
    from antmorph.render.backend import BackendError

    written = []
    for index, row in enumerate(rows, start=1):
        if not row.used:  # no counted run: nothing the table shows to film
            continue
        run = row.used[0].run
        path = directory / f"filmstrip_{index}_run{run.id}.png"  # frames: PNG only
        bodies = ["standard", _hardest_body(row)]
        title = (f"{row.label} · run {run.id} {run.name} · evaluation episode 0 of protocol "
                 f"{protocol.name}, {protocol.max_steps} steps")  # fmt: skip
        try:
            written.append(filmstrip(store, run.id, bodies, path, steps=protocol.max_steps,
                                     title=title))  # fmt: skip
        except BackendError as error:
            Console(stderr=True).print(f"no filmstrips: {error}", markup=False)
            break
    return written


def _hardest_body(row) -> str:
    """The most reduced body of the leg set whose most reduced body scores lowest."""
    means = _body_means(row)
    if not means:
        return "FL-0.35"
    scores = row.used[0]
    deepest = max(scores.reductions[b] for b in means)
    return min((b for b in means if scores.reductions[b] == deepest), key=means.get)


def _rule_deltas(store, run, steps: int | None):
    """Δw of the ten most-followed rules over evaluation episode 0 of the ES mean on the
    standard body (the episode `evaluate` scores first)."""
    from antmorph.env.morphology import standard
    from antmorph.evolution.config import RunConfig
    from antmorph.evolution.episode import Episode
    from antmorph.evolution.es import ESState
    from antmorph.evolution.evaluation import episode_seed
    from antmorph.evolution.loop import spec_at
    from antmorph.policies import DeltaRecorder, rule_usage

    checkpoint = store.latest_checkpoint(run.id)
    config = RunConfig.from_dict(run.config)
    if checkpoint is None or config.model != "hebbian":
        return None
    steps = steps or config.episode_steps
    spec = spec_at(config, run.seed, checkpoint)
    episode = Episode(spec, max_steps=steps, port_version=config.port_version)
    recorder = DeltaRecorder(spec, max_steps=steps)
    episode.policy.recorder = recorder
    seed = episode_seed(run.seed, standard(), 0)
    outcome = episode.run(ESState.from_bytes(checkpoint.state).mean, seed=seed, training=False)
    usage = rule_usage(spec.assignment, spec.n_rules)
    counts = {int(rule): int(usage[rule]) for rule in recorder.rules}
    return recorder.as_dict(), counts, outcome.steps, seed


_ref = run_ref  # a run as typed: ASCII digits are an id, anything else a name
