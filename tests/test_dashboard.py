"""`antmorph dashboard` over HTTP: a real server (the command, in a subprocess) on a real SQLite
file, asked with plain HTTP requests. What a browser does with the pages is
tests/test_dashboard_browser.py's.

Each security promise of docs/dashboard.md has its test: loopback only without a token, the
token on every request off loopback (pages, live JSON, static files), other Host headers
refused, every stored text escaped, unknown ids a 404 page, no database password in any
answer, and the database's bytes as they were after every page and live poll.
"""

from __future__ import annotations

import json
import os
import re
import signal
import socket
import subprocess
import sys
import urllib.error
import urllib.request
from contextlib import contextmanager
from pathlib import Path

import pytest
from conftest import assert_one_error_line, digest, invoke
from stores import needs_postgres

XSS = "<script>alert(1)</script>"
PAGES = (
    "/",
    "/?state=FINISHED&sort=best",
    "/runs/1",
    "/runs/2",
    "/runs/rows",
    "/api/runs",
    "/api/runs/1/curves?after=-1",
    "/api/runs/1/curves?after=0",
    "/studies",
    "/table1",
    "/table1?protocol=tiny",
    "/compare",
    "/compare?protocol=tiny&model=demo*&model=demo-hml*",
    "/curves",
    "/curves.csv",
    "/static/uPlot.iife.min.js",
    "/static/dashboard.js",
)
"""Every kind of page and live answer the dashboard gives, over trained_db's two runs."""


class Served:
    """A running `antmorph dashboard` subprocess and the address it printed."""

    def __init__(self, process: subprocess.Popen, address: str) -> None:
        self.process, self.address = process, address
        self.base = address.split("?", 1)[0].rstrip("/")
        self.token = address.split("?token=", 1)[1] if "?token=" in address else None

    def get(self, path: str, headers: dict | None = None, *, token: bool = True):
        """(status, headers, body text) of GET ``path``, with the token as a bearer header
        unless ``token`` is False; redirects are not followed."""
        request = urllib.request.Request(self.base + path, headers=dict(headers or {}))
        if token and self.token:
            request.add_header("Authorization", f"Bearer {self.token}")
        opener = urllib.request.build_opener(_NoRedirect)
        try:
            with opener.open(request, timeout=60) as answer:
                return answer.status, answer.headers, answer.read().decode("utf-8", "replace")
        except urllib.error.HTTPError as error:
            return error.code, error.headers, error.read().decode("utf-8", "replace")


class _NoRedirect(urllib.request.HTTPRedirectHandler):
    def redirect_request(self, *args, **kwargs):
        return None


@contextmanager
def serve(db, *args: str):
    """`antmorph dashboard --db DB --port 0 ARGS` until the block ends (Ctrl-C then)."""
    process = subprocess.Popen(
        [sys.executable, "-m", "antmorph", "dashboard", "--db", str(db), "--port", "0", *args],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "COLUMNS": "100"},
    )
    try:
        line = process.stdout.readline()
        found = re.search(r"(http://\S+)", line)
        if found is None:
            process.kill()
            raise AssertionError(f"no address printed: {line!r} {process.stderr.read()}")
        yield Served(process, found.group(1))
    finally:
        if process.poll() is None:
            process.send_signal(signal.SIGINT)
            try:
                process.wait(timeout=60)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()
        err = process.stderr.read()
        assert "Traceback" not in err, err


@pytest.fixture
def tagged_db(trained_copy) -> Path:
    """trained_db's copy with a tag, a note and a name that are HTML, folded into one file."""
    invoke("tag", "mine", XSS, "--db", trained_copy, check=True)
    invoke(
        "note", "other", '<img src=x onerror="alert(2)"> & more', "--db", trained_copy, check=True
    )
    import sqlite3

    sqlite3.connect(trained_copy).close()
    return trained_copy


@pytest.mark.e2e
def test_every_page_answers_and_the_database_keeps_its_bytes(tagged_db):
    """Every page and live answer is 200, with no traceback; the file is byte-identical after
    all of them (the dashboard reads mode=ro), and it leaves no -wal or -shm holding data."""
    before = digest(tagged_db)
    with serve(tagged_db) as served:
        for _ in range(3):  # live polls again and again
            for path in PAGES:
                status, headers, body = served.get(path)
                assert status == 200, (path, status, body[:300])
                assert "Traceback" not in body
                assert headers["x-content-type-options"] == "nosniff"
                assert "frame-ancestors 'none'" in headers["content-security-policy"]
    assert digest(tagged_db) == before
    wal = Path(f"{tagged_db}-wal")
    assert not wal.exists() or wal.stat().st_size == 0


@pytest.mark.e2e
def test_only_get_is_answered(tagged_db):
    """No endpoint writes: a POST, PUT or DELETE anywhere is refused (405)."""
    with serve(tagged_db) as served:
        for method in ("POST", "PUT", "DELETE", "PATCH"):
            for path in ("/", "/runs/1", "/api/runs/1/curves"):
                request = urllib.request.Request(served.base + path, method=method, data=b"x")
                with pytest.raises(urllib.error.HTTPError) as refused:
                    urllib.request.urlopen(request, timeout=30)
                assert refused.value.code == 405, (method, path)


@pytest.mark.e2e
def test_stored_text_is_shown_as_text_never_as_html(tagged_db):
    with serve(tagged_db) as served:
        for path in ("/", "/runs/1", "/runs/2", "/runs/rows"):
            _, _, body = served.get(path)
            if path == "/runs/rows":
                body = json.loads(body)["html"]
            assert XSS not in body, path
            assert "onerror=" not in body.replace("onerror=&#34;", ""), path
            assert "<img src=x" not in body
        _, _, listing = served.get("/")
        assert "&lt;script&gt;alert(1)&lt;/script&gt;" in listing
        _, _, other = served.get("/runs/2")
        assert "&lt;img src=x onerror=&#34;alert(2)&#34;&gt; &amp; more" in other


@pytest.mark.e2e
@pytest.mark.parametrize(
    "path",
    [
        "/runs/99",
        "/runs/nobody",
        "/runs/%EF%BC%91",
        "/api/runs/99/curves",
        "/studies/nope",
        "/no/such/page",
    ],
)
def test_an_unknown_id_is_a_404_page_not_a_traceback(tagged_db, path):
    with serve(tagged_db) as served:
        status, _, body = served.get(path)
    assert status == 404, body[:300]
    assert "Traceback" not in body and "Not found" in body


@pytest.mark.e2e
def test_a_bad_live_query_is_refused_with_one_line(tagged_db):
    with serve(tagged_db) as served:
        status, _, body = served.get("/api/runs/1/curves?after=x")
    assert status == 400 and "Traceback" not in body


@pytest.mark.e2e
def test_live_curves_send_only_the_generations_after_the_one_asked(tagged_db):
    with serve(tagged_db) as served:
        _, _, every = served.get("/api/runs/1/curves?after=-1")
        _, _, newer = served.get("/api/runs/1/curves?after=0")
        _, _, named = served.get("/api/runs/mine/curves?after=-1")  # by name, as pages link
    every, newer, named = json.loads(every), json.loads(newer), json.loads(named)
    assert named["id"] == every["id"] == 1 and named["columns"] == every["columns"]
    assert every["columns"]["generation"] == [0, 1]
    assert newer["columns"]["generation"] == [1]
    assert newer["last"] == 1 and newer["state"] == "FINISHED"
    assert [m["generation"] for m in newer["merges"]] == [0]


@pytest.mark.e2e
def test_loopback_refuses_other_host_headers(tagged_db):
    """A page elsewhere that rebinds its name to 127.0.0.1 still sends its own Host header."""
    with serve(tagged_db) as served:
        status, _, _ = served.get("/", {"Host": "attacker.example"})
        assert status == 400
        assert served.get("/", {"Host": "localhost"})[0] == 200


def _free_loopback_alias() -> str:
    """127.0.0.2: this machine's, but not what the dashboard counts as loopback-only."""
    with socket.socket() as probe:
        probe.bind(("127.0.0.2", 0))
    return "127.0.0.2"


@pytest.mark.e2e
def test_off_loopback_every_request_needs_the_token(tagged_db):
    host = _free_loopback_alias()
    with serve(tagged_db, "--host", host) as served:
        assert served.token and len(served.token) >= 16  # made and printed
        for path in ("/", "/runs/1", "/api/runs/1/curves", "/static/dashboard.js", "/nope"):
            status, _, body = served.get(path, token=False)
            assert status == 401, path
            assert "token" in body and "Traceback" not in body
            assert served.get(path, {"Authorization": "Bearer wrong-token"}, token=False)[0] == 401
        assert served.get("/runs/1")[0] == 200
        # ?token= once: a cookie, and the same address without the token
        status, headers, _ = served.get(f"/runs/1?token={served.token}", token=False)
        assert status == 303 and headers["location"] == "/runs/1"
        cookie = headers["set-cookie"]
        assert "HttpOnly" in cookie and "SameSite=strict" in cookie.replace("Strict", "strict")
        value = cookie.split(";", 1)[0]
        assert served.get("/api/runs/1/curves", {"Cookie": value}, token=False)[0] == 200


@pytest.mark.e2e
def test_a_token_given_on_loopback_is_required_too(tagged_db):
    with serve(tagged_db, "--token", "correct-horse-battery") as served:
        assert served.token == "correct-horse-battery"
        assert served.get("/", token=False)[0] == 401
        assert served.get("/")[0] == 200


@pytest.mark.e2e
def test_the_dashboards_database_descriptor_is_read_only(tagged_db):
    """The dashboard's process holds the database file open O_RDONLY (mode=ro): it cannot
    write it, whatever a page asks."""
    with serve(tagged_db) as served:
        assert served.get("/runs/1")[0] == 200
        fds = Path(f"/proc/{served.process.pid}/fd")
        flags = []
        for fd in fds.iterdir():
            try:
                target = os.readlink(fd)
            except OSError:
                continue
            if target == str(tagged_db):
                info = (Path(f"/proc/{served.process.pid}/fdinfo") / fd.name).read_text()
                flags.append(int(re.search(r"flags:\s+(\d+)", info).group(1), 8))
    assert flags, "the dashboard never opened the database"
    assert all(flag & os.O_ACCMODE == os.O_RDONLY for flag in flags), [oct(f) for f in flags]


@pytest.mark.e2e
def test_user_errors_are_one_line(tmp_path, tagged_db):
    missing = tmp_path / "none.db"
    result = subprocess.run(
        [sys.executable, "-m", "antmorph", "dashboard", "--db", str(missing)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert_one_error_line(result, str(missing))
    assert not missing.exists()
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 0))
        taken.listen(1)
        port = taken.getsockname()[1]
        result = subprocess.run(
            [
                sys.executable,
                "-m",
                "antmorph",
                "dashboard",
                "--db",
                str(tagged_db),
                "--port",
                str(port),
            ],
            capture_output=True,
            text=True,
            timeout=120,
        )
    assert_one_error_line(result, f"127.0.0.1:{port}")
    result = invoke("dashboard", "--db", tagged_db, "--token", "short")
    assert_one_error_line(result, "--token")


@pytest.mark.e2e
def test_without_the_extra_the_command_says_how_to_add_it(tagged_db):
    """`pip install antmorph` without `[dashboard]`: one line naming the extra, no traceback."""
    hide = "import sys; sys.modules['starlette'] = None; sys.modules['uvicorn'] = None; "
    run = "from antmorph.cli import main; main()"
    result = subprocess.run(
        [sys.executable, "-c", hide + run, "dashboard", "--db", str(tagged_db)],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert_one_error_line(result, "starlette, uvicorn", "antmorph[dashboard]")


@needs_postgres
@pytest.mark.postgres
@pytest.mark.e2e
def test_no_database_password_reaches_the_browser(tmp_path):
    """On PostgreSQL with a password in the URL (the test server trusts its socket, so any
    password connects): no page, live answer or printed address holds it."""
    from sqlalchemy.engine import make_url
    from stores import drop_postgres_database, empty_postgres_database

    url = empty_postgres_database()
    secret = "s3cret-pw-in-url"
    with_password = make_url(url).set(password=secret).render_as_string(hide_password=False)
    try:
        invoke(
            "run",
            "--preset",
            "demo",
            "--generations",
            "2",
            "--popsize",
            "4",
            "--episode-steps",
            "20",
            "--set",
            "n_rules=16",
            "--set",
            "hidden=4,4",
            "--executor",
            "serial",
            "--quiet",
            "--db",
            with_password,
            check=True,
        )
        with serve(with_password) as served:
            for path in (
                "/",
                "/runs/1",
                "/api/runs/1/curves",
                "/api/runs",
                "/studies",
                "/table1",
                "/curves",
                "/runs/99",
            ):
                status, headers, body = served.get(path)
                assert secret not in body and secret not in str(headers), path
            assert secret not in served.address
        assert secret not in served.process.stdout.read()
    finally:
        drop_postgres_database(url)


def test_the_package_ships_its_chart_library():
    """uPlot and its licence are inside the package: a machine without internet gets the
    whole page."""
    import antmorph.dashboard

    static = Path(antmorph.dashboard.__file__).parent / "static"
    assert (static / "uPlot.iife.min.js").stat().st_size > 40_000
    assert "MIT" in (static / "uPlot.LICENSE").read_text()


def test_a_studys_eta_is_the_work_left_at_the_running_tasks_present_pace(tmp_path):
    """As `study show --watch`: a study whose training task commits a generation every 10 s
    and is half done has the rest of its planned steps ahead at that pace, whatever its start
    cost (the average since the start would carry a slow first minute along)."""
    import sqlite3

    import antmorph
    from antmorph.dashboard import reads

    db = tmp_path / "study.db"
    small = ["--scale", "quick", "--models", "abcd", "--seeds", "1", "--protocol", "tiny",
             "--morphologies", "standard", "--episodes", "1", "--episode-steps", "10",
             "--set", "generations=4", "--set", "popsize=4", "--set", "episode_steps=10",
             "--set", "hidden=4,4", "--branches", "0", "--no-figures",
             "--report-dir", tmp_path / "report"]  # fmt: skip
    invoke("study", "create", "s", *small, "--db", db, check=True)
    invoke("study", "run", "s", "--executor", "serial", "--quiet", "--db", db, check=True)
    connection = sqlite3.connect(db)
    with connection:  # back to the middle of its run: 4 of 8 generations, 10 s each
        connection.execute(
            "UPDATE study_tasks SET state = CASE kind WHEN 'run' THEN 'RUNNING' ELSE 'PENDING' "
            "END, finished_at = NULL, started_at = CASE kind WHEN 'run' THEN 1 ELSE NULL END"
        )
        connection.execute(
            "UPDATE runs SET status = 'RUNNING', ended_at = NULL, heartbeat_at = 1e12, "
            "config = json_set(config, '$.generations', 8)"
        )
        connection.execute("UPDATE generations SET wall_time_s = 10")
        costs = dict(
            connection.execute("SELECT kind, sum(cost_steps) FROM study_tasks GROUP BY kind")
        )
    connection.close()
    with antmorph.open(db) as client:
        shown = reads.study(client, "s", now=10_000.0)
    left = costs["run"] / 2 + costs["evaluate"] + costs.get("report", 0)
    assert shown["fraction"] == pytest.approx(costs["run"] / 2 / sum(costs.values()))
    assert shown["eta_s"] == pytest.approx(left / (costs["run"] / 8 / 10))
    average = shown["wall_s"] * (1 - shown["fraction"]) / shown["fraction"]  # 10,000 s for half
    assert shown["eta_s"] < average / 10
