"""Made with antmorph 0.3.0 (schema 4) at commit 9811bc7: the file the schema 4 → 5 upgrade test
starts from (`python tests/data/make_schema4.py tests/data/schema4.sqlite`): the schema-3 file's
runs, plus a deleted run (so that an upgrade has an id gap to keep) and a small study."""
import subprocess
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
    gone = experiment.start(store, st, 2, ex, name="deleted-later", preset="static")
cli = [sys.executable, "-m", "antmorph"]
subprocess.run([*cli, "rm", "deleted-later", "--yes", "--db", path], check=True)
subprocess.run([*cli, "study", "create", "tiny-study", "--scale", "quick", "--seeds", "0,1",
                "--models", "static", "--set", "popsize=4", "--set", "generations=2",
                "--set", "episode_steps=15", "--no-figures", "--db", path], check=True)
print("ok")
