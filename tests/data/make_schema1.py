"""Made with antmorph 0.1.0 (schema 1) at commit 0305b0c: the file upgrade tests start from."""
import sys

from antmorph import experiment
from antmorph.evaluate import evaluate_run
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
    evaluate_run(store, r1, ex, episodes=2, morphologies=[standard(), by_name("FL-0.35")])
    custom = [by_name("0.4,0.4,0.38,0.4")]
    evaluate_run(store, r1, ex, episodes=1, morphologies=custom, max_steps=10)
    evaluate_run(store, r2, ex, episodes=2, morphologies=[standard(), by_name("BR-0.39")])
print("ok")
