"""Policies from elsewhere as users hand them over (issue 31): damaged policy files, policies that
raise or return NaN, scoring without a database, the port a policy plays on and where a function
comes from as part of its identity, and the rows antmorph 0.6 stored for them.

Every refusal is one `error:` line (or one ValueError from Python) that leaves an existing
database byte-identical and makes no new file. Episodes are real and tiny: two bodies, one or two
episodes of a few steps, in this process.
"""

from __future__ import annotations

import hashlib
import io
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest
from conftest import assert_one_error_line, digest

import antmorph
from antmorph.env.morphology import by_name, standard
from antmorph.evolution.evaluation import EvaluationProtocol

TINY = EvaluationProtocol("tiny-ext", (standard(), by_name("FL-0.35")), 1, 5)
"""Two bodies, one 5-step episode each: what these tests score on."""

OPTIONS = ("--protocol", "tiny-ext", "--morphologies", "standard,FL-0.35")
OPTIONS += ("--episodes", "1", "--episode-steps", "5", "--quiet")
"""TINY as the command line asks for it."""


def zero(observation: np.ndarray) -> np.ndarray:
    return np.zeros(8)


@pytest.fixture(scope="module")
def exported(tmp_path_factory, trained_db) -> Path:
    """Run 'mine' of the session's trained database as a policy file (port 2)."""
    from conftest import invoke

    path = tmp_path_factory.mktemp("policy") / "mine.npz"
    invoke("export", "mine", "--policy", path, "--db", trained_db, check=True)
    return path


@pytest.fixture
def modules(tmp_path, monkeypatch) -> Path:
    """A folder of policy modules, the current directory (``--policy MODULE:FUNCTION``)."""
    (tmp_path / "mypols.py").write_text(
        "import numpy as np\n"
        "def zero(observation):\n    return np.zeros(8)\n"
        "def boom(observation):\n    return 1 / 0\n"
        "def nan(observation):\n    return np.full(8, np.nan)\n"
        "def short(observation):\n    return np.zeros(3)\n"
        "def text(observation):\n    return 'forward'\n"
        "CONSTANT = 3\n"
    )
    (tmp_path / "otherpols.py").write_text(
        "import numpy as np\ndef zero(observation):\n    return np.full(8, 0.5)\n"
    )
    (tmp_path / "broken.py").write_text("raise RuntimeError('this module does not import')\n")
    monkeypatch.chdir(tmp_path)
    monkeypatch.syspath_prepend(str(tmp_path))
    return tmp_path


def evaluate(cli, db: Path, policy: object, *args: str):
    return cli("evaluate", "--policy", policy, *OPTIONS, *args, "--db", db)


def refused(cli, db: Path, policy: object, *args: str, fragments=()) -> str:
    """`evaluate --policy` is one error line; an existing database keeps its bytes, a missing
    one is not created."""
    before = digest(db) if db.exists() else None
    line = assert_one_error_line(evaluate(cli, db, policy, *args), *fragments)
    assert (digest(db) if db.exists() else None) == before, (policy, line)
    return line


# -- item 1: damaged policy files ------------------------------------------------------------------


def _archive(
    meta: object, arrays: dict[str, np.ndarray], *, raw_meta: bytes | None = None
) -> bytes:
    """An .npz of these arrays and this meta (JSON, or ``raw_meta`` as the meta's text)."""
    buffer = io.BytesIO()
    members = dict(arrays)
    if meta is not _MISSING:
        text = raw_meta.decode() if raw_meta is not None else json.dumps(meta)
        members["meta"] = np.array(text)
    np.savez(buffer, **members)
    return buffer.getvalue()


_MISSING = object()


def damaged_variants(path: Path) -> dict[str, bytes]:
    """Every way a policy file can be wrong that these tests could think of, each from the real
    file at ``path``: cut short, not an archive, a key gone, a value of the wrong type or out of
    range, parameters that are not finite, a rule assignment that does not fit."""
    data = path.read_bytes()
    with np.load(path) as archive:
        meta = json.loads(str(archive["meta"]))
        arrays = {k: archive[k] for k in archive.files if k != "meta"}
    variants: dict[str, bytes] = {"empty": b"", "text": b"a policy, honestly\n"}
    for fraction in (0.01, 0.1, 0.3, 0.5, 0.7, 0.9, 0.99):
        variants[f"cut at {fraction:.0%}"] = data[: int(len(data) * fraction)]
    npy = io.BytesIO()
    np.save(npy, arrays["params"])
    variants["a .npy renamed"] = npy.getvalue()
    variants["an empty archive"] = _archive(_MISSING, {})
    variants["no meta"] = _archive(_MISSING, arrays)
    variants["meta not JSON"] = _archive(meta, arrays, raw_meta=b"{not json")
    for value in ([], "x", 5, None):
        variants[f"meta {value!r}"] = _archive(value, arrays)
    for key in ("params", "assignment"):
        variants[f"no {key}"] = _archive(meta, {k: v for k, v in arrays.items() if k != key})
    wrong = (None, "x", [], {}, True, -1, 1.5, 10**30)
    for key in meta:
        if key != "origin":  # where it came from: optional
            variants[f"no meta.{key}"] = _archive(
                {k: v for k, v in meta.items() if k != key}, arrays
            )
        for value in wrong:
            if (key, type(value)) in (("origin", dict), ("antmorph_version", str)):
                continue  # an empty origin is an origin, any text a version
            variants[f"meta.{key} = {value!r}"] = _archive({**meta, key: value}, arrays)
    for key in meta["spec"]:
        spec = {k: v for k, v in meta["spec"].items() if k != key}
        variants[f"no spec.{key}"] = _archive({**meta, "spec": spec}, arrays)
        for value in wrong:
            if key == "input_noise" and value in (1.5, 10**30):
                continue  # a noise a file may hold (it is for training episodes only)
            variants[f"spec.{key} = {value!r}"] = _archive(
                {**meta, "spec": {**meta["spec"], key: value}}, arrays
            )
    for hidden in ([4, "4"], [0, 4], [4.5, 4], [], [-1, 4], [4, 4, 4], [10**9, 10**9]):
        spec = {**meta["spec"], "hidden": hidden}
        variants[f"spec.hidden = {hidden!r}"] = _archive({**meta, "spec": spec}, arrays)
    for port in (0, 3, "2", 2.0, True):
        variants[f"port_version {port!r}"] = _archive({**meta, "port_version": port}, arrays)
    for steps in (0, 10**7, 5.0):
        variants[f"max_steps {steps!r}"] = _archive({**meta, "max_steps": steps}, arrays)
    variants["format_version 2"] = _archive({**meta, "format_version": 2}, arrays)
    variants["another format"] = _archive({**meta, "format": "npz"}, arrays)
    variants["spec.kind unknown"] = _archive(
        {**meta, "spec": {**meta["spec"], "kind": "quantum"}}, arrays
    )
    params, assignment = arrays["params"], arrays["assignment"]
    for label, value in (
        ("NaN", np.where(np.arange(params.size) == 3, np.nan, params)),
        ("inf", np.full_like(params, np.inf)),
        ("one short", params[:-1]),
        ("2-D", params.reshape(1, -1)),
        ("integers", params.astype(np.int64)),
        ("text", np.array(["x"] * params.size)),
        ("none", np.zeros(0)),
    ):
        variants[f"params {label}"] = _archive(meta, {**arrays, "params": value})
    for label, value in (
        ("one short", assignment[:-1]),
        ("out of range", assignment + 1000),
        ("negative", assignment - 1000),
        ("floats", assignment.astype(np.float64)),
        ("2-D", assignment.reshape(1, -1)),
    ):
        variants[f"assignment {label}"] = _archive(meta, {**arrays, "assignment": value})
    corrupt = bytearray(data)  # a byte of the parameters' compressed-less data: a bad CRC
    corrupt[data.index(b"params.npy") + 200] ^= 0xFF
    variants["a member's bytes changed"] = bytes(corrupt)
    return variants


def test_every_damaged_policy_file_is_one_error_line_and_stores_nothing(
    cli, exported, trained_copy, tmp_path
):
    """Before: an empty file printed `Aborted!`, a renamed .npy a TypeError traceback, and 11
    of 98 damaged variants a KeyError, TypeError or EOFError traceback."""
    variants = damaged_variants(exported)
    assert len(variants) > 150
    missing = tmp_path / "never.db"
    for label, content in variants.items():
        path = tmp_path / "damaged.npz"
        path.write_bytes(content)
        with pytest.raises(ValueError) as raised:
            antmorph.load_policy(path)
            pytest.fail(f"{label}: loaded")
        assert "\n" not in str(raised.value), label
        for db in (missing, trained_copy):
            line = refused(cli, db, path)
            assert "damaged.npz" in line, (label, line)
        assert not missing.exists(), label


def test_a_flipped_byte_anywhere_loads_or_is_one_value_error(exported, tmp_path):
    """A zip holds bytes no reader checks (timestamps, padding): a flip there still loads the
    same policy; a flip anywhere else is a ValueError, never another exception."""
    data = exported.read_bytes()
    original = antmorph.load_policy(exported)
    path = tmp_path / "flipped.npz"
    for offset in range(0, len(data), 7):
        flipped = bytearray(data)
        flipped[offset] ^= 0x55
        path.write_bytes(bytes(flipped))
        try:
            loaded = antmorph.load_policy(path)
        except ValueError:
            continue
        assert loaded.port_version in (1, 2) and loaded.params.shape == original.params.shape


# -- item 2: a policy that fails stores nothing ------------------------------------------------


@pytest.mark.parametrize(
    "policy, fragments",
    [
        ("mypols:boom", ("mypols:boom", "ZeroDivisionError: division by zero", "nothing")),
        ("mypols:nan", ("non-finite action", "nothing was stored")),
        ("mypols:short", ("shape (3,)", "nothing was stored")),
        ("mypols:text", ("it returned str 'forward', not 8 numbers", "nothing was stored")),
        ("mypols:CONSTANT", ("is not callable (int)", "a function observation -> action")),
        ("broken:anything", ("importing broken raised RuntimeError",)),
    ],
)
def test_a_policy_that_fails_is_one_line_and_changes_no_database(
    cli, modules, trained_copy, policy, fragments
):
    """Before: a policy that raised printed a traceback and left a new database file; one that
    returned NaN or the wrong shape was refused in one line, but its run and protocol were
    stored."""
    refused(cli, modules / "new.db", policy, fragments=fragments)
    assert not (modules / "new.db").exists()
    refused(cli, trained_copy, policy, fragments=fragments)


def test_a_policy_file_of_nan_parameters_is_refused_before_anything(
    cli, exported, trained_copy, tmp_path
):
    policy = antmorph.load_policy(exported)
    path = tmp_path / "nan.npz"
    antmorph.TrainedPolicy(policy.spec, np.full(policy.params.size, np.nan)).save(path)
    for db in (tmp_path / "new.db", trained_copy):
        refused(cli, db, path, fragments=("params are not finite",))
    assert not (tmp_path / "new.db").exists()


def test_from_python_a_failing_policy_raises_one_value_error_with_its_own_cause(
    trained_copy, tmp_path
):
    before = digest(trained_copy)
    for db in (tmp_path / "new.db", trained_copy):
        with pytest.raises(ValueError, match="ZeroDivisionError") as raised:
            antmorph.evaluate_policy(lambda o: 1 / 0, TINY, db=db, name="boom")
        assert type(raised.value).__name__ == "PolicyError"  # external.PolicyError
        assert isinstance(raised.value.__cause__, ZeroDivisionError)
    assert not (tmp_path / "new.db").exists() and digest(trained_copy) == before


class FailsAfter:
    """A policy that plays ``episodes`` episodes, then raises at the next one's first step."""

    def __init__(self, episodes: int) -> None:
        self.left = episodes

    def reset(self, seed) -> None:
        self.left -= 1

    def act(self, observation):
        if self.left < 0:
            raise RuntimeError("out of luck")
        return np.zeros(8)


def test_a_policy_that_fails_later_keeps_the_chunks_before_and_says_so(tmp_path):
    """The first chunk (100 episodes) is stored; the failure in the second says how many are
    and that scoring again continues, as after Ctrl-C."""
    db = tmp_path / "runs.db"
    protocol = EvaluationProtocol("sixty", (standard(), by_name("FL-0.35")), 60, 3)
    message = "100 of 120 episodes are stored; scoring it again continues from there"
    with pytest.raises(ValueError, match=message):
        antmorph.evaluate_policy(FailsAfter(100), protocol, db=db, name="later")
    again = antmorph.evaluate_policy(FailsAfter(100), protocol, db=db, name="later")
    assert again.added == 20 and again.complete


# -- item 3: db=None scores and stores nothing --------------------------------------------------


def test_without_a_database_a_policy_is_scored_and_nothing_is_stored(tmp_path, monkeypatch):
    """Before: db=None made ./antmorph.db (and kept it when the policy raised)."""
    monkeypatch.chdir(tmp_path)
    monkeypatch.delenv("ANTMORPH_DB", raising=False)
    score = antmorph.evaluate_policy(zero, TINY, name="zero")
    assert score.run_id is None and score.run_name == "zero-s0"
    assert score.complete and score.added == 2 and score.original is not None
    stored = antmorph.evaluate_policy(zero, TINY, db=tmp_path / "runs.db", name="zero")
    assert (score.original, score.novel) == (stored.original, stored.novel)
    (tmp_path / "runs.db").unlink()
    with pytest.raises(ValueError, match="ZeroDivisionError"):
        antmorph.evaluate_policy(lambda o: 1 / 0, TINY, name="boom")
    with pytest.raises(ValueError, match="unknown evaluation protocol"):
        antmorph.evaluate_policy(zero, "short", name="zero")  # no database: no stored protocol
    assert sorted(p.name for p in tmp_path.iterdir()) == []


# -- item 6 and issue 35: the port and a function's module are part of the identity ------------


def _port_one_copy(exported: Path, tmp_path: Path) -> Path:
    """The same genome and network as ``exported``, trained (so scored) on port 1."""
    policy = antmorph.load_policy(exported)
    path = tmp_path / "mine-port1.npz"
    antmorph.TrainedPolicy(policy.spec, policy.params, 1, policy.max_steps).save(path)
    assert antmorph.load_policy(path).content_hash == policy.content_hash
    return path


def test_one_genome_on_two_ports_is_two_models(cli, exported, tmp_path):
    """Before: the port-1 copy found the port-2 file's row by its content hash: 0 episodes
    added, --name ignored, the port-2 scores printed."""
    db = tmp_path / "runs.db"
    first = evaluate(cli, db, exported, "--name", "two", "--json")
    assert first.exit_code == 0, first.stderr
    port_one = _port_one_copy(exported, tmp_path)
    second = evaluate(cli, db, port_one, "--name", "one", "--json")
    assert second.exit_code == 0, second.stderr
    [two], [one] = json.loads(first.stdout), json.loads(second.stdout)
    assert (two["name"], one["name"]) == ("two-s0", "one-s0")
    assert one["added"] == 2 and one["original"] != two["original"]
    refused(
        cli,
        db,
        port_one,
        *("--name", "two", "--seed", "1"),
        fragments=("holds this policy's scores on port 2", "new name for port 1"),
    )
    with antmorph.open(db) as client:
        runs = client.runs().set_index("name")
        assert runs.loc["one-s0", "model_id"] != runs.loc["two-s0", "model_id"]
        assert client.run("one-s0").config["port_version"] == 1
        assert "port_version" not in client.run("two-s0").config  # as 0.6 stored it


def test_a_function_on_another_port_is_another_model_and_unknown_ports_are_refused(tmp_path):
    """Before: port_version=1 after a port-2 call added nothing and returned port 2's scores."""
    db = tmp_path / "runs.db"
    walk = lambda o: np.tanh(o[:8])  # noqa: E731
    two = antmorph.evaluate_policy(walk, TINY, db=db, name="walk")
    with pytest.raises(ValueError, match="new name for port 1"):
        antmorph.evaluate_policy(walk, TINY, db=db, name="walk", port_version=1)
    one = antmorph.evaluate_policy(walk, TINY, db=db, name="walk1", port_version=1)
    assert one.added == 2 and one.original != two.original
    before = digest(db)
    for port in (0, 3, True, "2"):
        with pytest.raises(ValueError, match="port"):
            antmorph.evaluate_policy(walk, TINY, db=db, name="walk", port_version=port)
    assert digest(db) == before


def test_two_modules_functions_of_one_name_are_two_policies(cli, modules):
    """Issue 35. Before: `otherpols:zero` was the identity `name:zero` of `mypols:zero`, and
    silently reused its scores."""
    db = modules / "runs.db"
    refused(cli, db, "mypols:zero", "--name", "z\u202e", fragments=("format characters",))
    assert not db.exists()
    assert evaluate(cli, db, "mypols:zero").exit_code == 0
    refused(cli, db, "otherpols:zero", fragments=("mypols:zero", "give this policy a new name"))
    refused(cli, db, "otherpols:zero", "--seed", "1", fragments=("another policy (mypols:zero)",))
    other = evaluate(cli, db, "otherpols:zero", "--name", "half", "--json")
    assert other.exit_code == 0, other.stderr
    assert json.loads(other.stdout)[0]["added"] == 2
    again = evaluate(cli, db, "mypols:zero", "--json")  # found by its identity: nothing new
    assert json.loads(again.stdout)[0]["added"] == 0


def test_rows_antmorph_0_6_stored_are_found_and_keep_their_model(cli, exported, modules):
    """0.6 stored a function's row as `name:NAME` (its source `module:function`) and no port,
    and a file's as its content hash and no port. Scoring the same policy again finds them
    (nothing added); a new seed of the same policy pools with them into one Table 1 row; a
    file's row keeps the model id 0.6 gave it."""
    from antmorph.evolution.evaluation import score_external
    from antmorph.store import RunStore

    db = modules / "runs.db"
    with RunStore(db) as store:  # exactly the rows 0.6's `evaluate --policy` wrote
        score_external(
            store, zero, "zero", TINY, identity="name:zero", source="mypols:zero", port_version=2
        )
    assert evaluate(cli, db, exported).exit_code == 0  # a file's row: 0.6's form, port 2
    with antmorph.open(db) as client:
        stored = {name: client.run(name).config for name in ("zero-s0", "mine-s0")}
        file_model = client.runs().set_index("name").loc["mine-s0", "model_id"]
    assert stored["zero-s0"] == {
        "external": "name:zero",
        "name": "zero",
        "description": "mypols:zero",
    }
    payload = {"config": {"external": stored["mine-s0"]["external"]}, "branch": None}
    assert file_model == hashlib.sha256(json.dumps(payload, sort_keys=True).encode()).hexdigest()

    again = evaluate(cli, db, "mypols:zero", "--json")
    assert again.exit_code == 0, again.stderr
    [found] = json.loads(again.stdout)
    assert (found["name"], found["added"]) == ("zero-s0", 0)
    assert evaluate(cli, db, "mypols:zero", "--seed", "1").exit_code == 0
    assert json.loads(evaluate(cli, db, exported, "--json").stdout)[0]["added"] == 0
    with antmorph.open(db) as client:
        table = client.table1("tiny-ext").set_index("label")
        assert table.loc["zero (external)", "runs"] == ("zero-s0", "zero-s1")
        assert client.runs().set_index("name").loc["mine-s0", "model_id"] == file_model
    assert cli("db", "check", "--db", db).exit_code == 0


def test_a_zip_member_named_meta_that_is_not_an_array_is_refused(tmp_path):
    """A zip that is no NumPy archive at all, named .npz."""
    path = tmp_path / "plain.npz"
    with zipfile.ZipFile(path, "w") as archive:
        archive.writestr("meta.npy", b"not an array")
    with pytest.raises(ValueError, match="not an antmorph policy file"):
        antmorph.load_policy(path)
