"""Made with antmorph 0.2.0 (schema 3) at commit 7c4630f: the file the schema 3 → 4 upgrade test
starts from (`python tests/data/make_schema3.py tests/data/schema3.sqlite`)."""
import sys

from antmorph import experiment
from antmorph.evaluate import EvaluationProtocol, evaluate_run
from antmorph.exec import SerialExecutor
from antmorph.morphology import by_name, standard
from antmorph.presets import RunConfig
from antmorph.store import RunStore

path = sys.argv[1]
with RunStore(path) as store, SerialExecutor() as ex:
    heb = RunConfig("hebbian", hidden=(4, 4), n_rules=16, generations=4, popsize=4,
                    episode_steps=15, merge_at=(2,), checkpoint_every=2)
    r1 = experiment.start(store, heb, 3, ex, name="heb-s3", preset="demo")
    st = RunConfig("static", hidden=(4, 4), generations=2, popsize=4, episode_steps=15)
    r2 = experiment.start(store, st, 1, ex, name="static-s1", preset="static")
    ev = store.merge_events(r1)[0]
    experiment.branch(store, ev.id, ex, name="heb-s3-8rules")
    tiny = EvaluationProtocol("tiny", (standard(), by_name("FL-0.35")), 2, 15)
    evaluate_run(store, r1, ex, tiny)
    evaluate_run(store, r2, ex, tiny)
    store.tag_run(r1, ["paper", "seed-3"])
    store.note_run(r2, "a static baseline")
print("ok")
