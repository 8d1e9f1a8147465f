"""Made with antmorph 0.4.0 (schema 5) at commit cc96cae: the file the schema 5 → 6 upgrade test
starts from (`python tests/data/make_schema5.py tests/data/schema5.sqlite`): a static run
evaluated on the standard body, FL-0.35 and a body by lengths, 2 episodes × 15 steps each."""
import sys

from antmorph.env.morphology import by_name, standard
from antmorph.evolution.config import RunConfig
from antmorph.evolution.es import ESSettings
from antmorph.evolution.evaluation import EvaluationProtocol, evaluate_run
from antmorph.evolution.loop import start
from antmorph.exec import SerialExecutor
from antmorph.store import RunStore

path = sys.argv[1]
with RunStore(path) as store, SerialExecutor() as ex:
    config = RunConfig("static", hidden=(4, 4), generations=2, es=ESSettings(popsize=4),
                       episode_steps=15)
    run = start(store, config, 1, ex, name="static-s1", preset="static")
    bodies = (standard(), by_name("FL-0.35"), by_name("0.4/0.4/0.3/0.4"))
    evaluate_run(store, run, ex, EvaluationProtocol("tiny", bodies, 2, 15))
print("ok")
