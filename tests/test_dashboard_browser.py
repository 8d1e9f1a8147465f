"""`antmorph dashboard` in a real browser: Debian's headless Chromium driven by Playwright
against the command's own server (tests/test_dashboard.py's ``serve``), on real SQLite files
that real `antmorph` processes train into.

Skipped, in one line, where no Chromium or no Playwright is installed (.ci/run installs both).
With ``$ANTMORPH_SCREENSHOTS`` set to a folder, the page test also leaves a screenshot of every
page at 1280×800 and at a phone's 390×844 there (docs/img/dashboard/ holds the main ones).
"""

from __future__ import annotations

import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import test_dashboard
from conftest import TINY_STUDY, invoke
from test_dashboard import XSS, serve

tagged_db = test_dashboard.tagged_db  # the fixture: trained_db's copy with HTML in its texts

CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"
ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
]
"""No sandbox (root in a container), no network of its own: the machine has no internet."""

try:
    from playwright.sync_api import sync_playwright
except ImportError:  # pragma: no cover - the skip below says so
    sync_playwright = None

pytestmark = [
    pytest.mark.browser,
    pytest.mark.e2e,  # each test serves the dashboard from an `antmorph dashboard` process
    pytest.mark.skipif(
        sync_playwright is None or not Path(CHROMIUM).exists(),
        reason="no browser: apt-get install chromium and pip install playwright (see .ci/run)",
    ),
]

WAIT_MS = 240_000
"""How long a page may take to show what a training process commits (a loaded machine)."""


@pytest.fixture(scope="module")
def browser():
    with sync_playwright() as playwright:
        chromium = playwright.chromium.launch(executable_path=CHROMIUM, args=ARGS)
        yield chromium
        chromium.close()


class Watched:
    """A page whose console errors and uncaught exceptions are kept."""

    def __init__(self, browser, width: int = 1280, height: int = 800) -> None:
        self.page = browser.new_page(viewport={"width": width, "height": height})
        self.errors: list[str] = []
        self.dialogs: list[str] = []
        self.page.on("console", lambda m: self.errors.append(m.text) if m.type == "error" else None)
        self.page.on("pageerror", lambda e: self.errors.append(str(e)))
        self.page.on("dialog", lambda d: (self.dialogs.append(d.message), d.dismiss()))

    def close(self) -> None:
        self.page.close()


PAGES = {
    "runs": "/",
    "run": "/runs/1",
    "run-unevaluated": "/runs/2",
    "studies": "/studies",
    "table1": "/table1?protocol=tiny",
    "compare": "/compare?protocol=tiny&model=demo*&model=demo-hml*",
    "curves": "/curves",
}


def test_every_page_loads_with_no_console_error(browser, tagged_db):
    """Each page, at 1280×800 and at phone width, loads its scripts and draws its charts with no
    console error and no uncaught exception; the run page's chart holds the run's points."""
    shots = os.environ.get("ANTMORPH_SCREENSHOTS")
    with serve(tagged_db) as served:
        for width, height, size in ((1280, 800, "wide"), (390, 844, "phone")):
            watched = Watched(browser, width, height)
            for name, path in PAGES.items():
                watched.page.goto(served.base + path)
                watched.page.wait_for_load_state("networkidle")
                if name == "run":
                    watched.page.wait_for_selector("#fitness-chart canvas")
                    assert watched.page.get_attribute("#fitness-chart", "data-points") == "2"
                if name == "curves":
                    watched.page.wait_for_selector("#models-chart canvas")
                if shots:
                    Path(shots).mkdir(parents=True, exist_ok=True)
                    watched.page.screenshot(path=f"{shots}/{name}-{size}.png", full_page=True)
                assert not watched.errors, (name, size, watched.errors)
            watched.close()


def test_a_tag_that_is_html_shows_as_text_and_runs_nothing(browser, tagged_db):
    with serve(tagged_db) as served:
        watched = Watched(browser)
        for path in ("/", "/runs/1", "/runs/2"):
            watched.page.goto(served.base + path)
            watched.page.wait_for_load_state("networkidle")
        watched.page.goto(served.base + "/")
        assert watched.page.locator(".tag").first.inner_text() == XSS
        watched.page.goto(served.base + "/runs/2")
        assert "onerror" in watched.page.locator(".note").inner_text()
        assert watched.dialogs == [] and not watched.errors
        watched.close()


def test_the_filters_and_the_search_keep_the_runs_they_name(browser, tagged_db):
    with serve(tagged_db) as served:
        watched = Watched(browser)
        page = watched.page
        page.goto(served.base + "/")
        assert page.locator("#runs-rows tr").count() == 2
        page.select_option("select[name=model]", "demo-hml*")
        page.click("button[type=submit]")
        page.wait_for_load_state("networkidle")
        names = page.locator("#runs-rows tr td:nth-child(2) a").all_inner_texts()
        assert names == ["other"]
        page.goto(served.base + "/")
        page.fill("input[name=q]", "<script>")  # the tag, searched as text
        page.press("input[name=q]", "Enter")
        page.wait_for_load_state("networkidle")
        assert page.locator("#runs-rows tr td:nth-child(2) a").all_inner_texts() == ["mine"]
        page.select_option("select[name=sort]", "best")
        page.fill("input[name=q]", "")
        page.click("button[type=submit]")
        page.wait_for_load_state("networkidle")
        assert page.locator("#runs-rows tr td:nth-child(2) a").all_inner_texts() == [
            "mine",
            "other",
        ]
        assert not watched.errors
        watched.close()


def test_off_loopback_the_page_needs_the_token_and_its_live_polls_carry_it(browser, tagged_db):
    with serve(tagged_db, "--host", "127.0.0.2") as served:
        watched = Watched(browser)
        page = watched.page
        answer = page.goto(served.base + "/runs/1")
        assert answer.status == 401 and "token is required" in page.inner_text("body")
        with page.expect_response(
            lambda r: "/api/runs/1/curves" in r.url and r.status == 200, timeout=WAIT_MS
        ):
            page.goto(served.address.replace("/?token=", "/runs/1?token="))
        assert "token=" not in page.url  # the redirect dropped it from the address
        assert page.locator("h1").inner_text().startswith("mine")
        watched.close()


def test_a_branchs_opening_merge_is_drawn_on_its_curve(browser, tmp_path):
    """A branch that merges at once (`branch --from-generation G --merge-at G+1`, as Evolve &
    Merge continues αABCD) stores its merge after G and its generations from G+1: the chart
    reaches back to the merge, so that its line is drawn."""
    db = tmp_path / "branched.db"
    serial = ["--executor", "serial", "--quiet", "--db", db]
    invoke("run", "--preset", "demo", "--generations", "2", "--popsize", "4",
           "--episode-steps", "50", "--set", "n_rules=16", "--set", "hidden=4,4",
           "--merge-at", "none", "--name", "straight", *serial, check=True)  # fmt: skip
    invoke("branch", "straight", "--from-generation", "1", "--merge-at", "2",
           "--generations", "4", *serial, check=True)  # fmt: skip
    with serve(db) as served:
        watched = Watched(browser)
        for path, merges in (("/runs/1", "0"), ("/runs/2", "1")):
            watched.page.goto(served.base + path)
            watched.page.wait_for_selector("#fitness-chart canvas")
            assert watched.page.get_attribute("#fitness-chart", "data-points") == "2", path
            assert watched.page.get_attribute("#fitness-chart", "data-merge-lines") == merges
        assert not watched.errors
        watched.close()


def test_merge_labels_stay_inside_the_plot_and_never_overlap(browser, tmp_path):
    """Merges one generation apart, as Evolve & Merge's 200 are on a phone's 160-pixel plot:
    every label is drawn inside the plot, and no two labels in one row overlap."""
    import json

    db = tmp_path / "merges.db"
    invoke("run", "--preset", "demo", "--generations", "5", "--popsize", "4",
           "--episode-steps", "50", "--set", "n_rules=16", "--set", "hidden=4,4",
           "--merge-at", "1,2,3,4", "--executor", "serial", "--quiet", "--db", db,
           check=True)  # fmt: skip
    with serve(db) as served:
        for width, height in ((390, 844), (1280, 800)):
            watched = Watched(browser, width, height)
            watched.page.goto(served.base + "/runs/1")
            watched.page.wait_for_selector("#fitness-chart canvas")
            assert watched.page.get_attribute("#fitness-chart", "data-merge-lines") == "4"
            labels = json.loads(watched.page.get_attribute("#fitness-chart", "data-merge-labels"))
            (left, right), boxes = labels["plot"], labels["boxes"]
            assert len(boxes) == 4
            for i, (start, end, row) in enumerate(boxes):
                assert left <= start < end <= right + 1, (width, boxes)
                for other_start, other_end, other_row in boxes[:i]:
                    assert row != other_row or end <= other_start or other_end <= start, (
                        width, boxes)  # fmt: skip
            assert not watched.errors
            watched.close()


def _until(page, predicate, what: str) -> None:
    """Wait until ``predicate()`` holds, letting the page run (its polls) in between; the
    page's own Content Security Policy forbids the string evaluation wait_for_function uses."""
    import time

    deadline = time.monotonic() + WAIT_MS / 1000
    while not predicate():
        assert time.monotonic() < deadline, f"the page never showed {what}"
        page.wait_for_timeout(250)


def _done(page) -> int:
    """The DONE count a study page shows (0 while none is)."""
    found = page.locator("#study-counts [data-state=DONE]")
    return int(found.inner_text().split()[0]) if found.count() else 0


def _train(db: Path, name: str, generations: int) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, "-m", "antmorph", "run", "--preset", "demo", "--name", name,
         "--generations", str(generations), "--popsize", "4", "--episode-steps", "200",
         "--set", "n_rules=16", "--set", "hidden=4,4", "--merge-at", "3",
         "--executor", "serial", "--quiet", "--db", str(db)],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )  # fmt: skip


def _wait_for_generation(db: Path, process: subprocess.Popen, generations: int = 1) -> None:
    """Until the run process has committed ``generations`` (read-only, from this process)."""
    import time

    import antmorph
    from antmorph.store import MissingDatabaseError

    while process.poll() is None:
        runs = ()
        try:
            if db.exists():
                with antmorph.open(db) as view:
                    runs = view.runs()
        except MissingDatabaseError:  # the file is there, its schema not yet committed
            pass
        if len(runs) and int(runs["generations_done"].iloc[-1]) >= generations:
            return
        time.sleep(0.2)
    raise AssertionError(f"the run stopped first: {process.stderr.read()}")


@pytest.mark.slow
@pytest.mark.e2e
def test_a_curve_gains_points_while_a_run_trains_and_shows_stale_when_it_is_killed(
    browser, tmp_path
):
    """The run page, opened while another process trains, draws each new generation without
    a reload (its merge too); SIGKILL of the trainer makes it STALE on the page (the holder is
    gone from this host: the liveness rule says so at once)."""
    db = tmp_path / "live.db"
    trainer = _train(db, "live", 400)
    try:
        _wait_for_generation(db, trainer)
        with serve(db) as served:
            watched = Watched(browser)
            page = watched.page
            page.goto(served.base + "/runs/1")
            page.wait_for_selector("#fitness-chart canvas")
            first = int(page.get_attribute("#fitness-chart", "data-points"))
            target = max(first, 4) + 2  # past the merge after generation 3, and two more

            def points() -> int:
                return int(page.get_attribute("#fitness-chart", "data-points"))

            _until(page, lambda: points() >= target, f"{target} generations")
            assert page.locator("#run-state").inner_text() == "RUNNING"
            assert page.evaluate("window.location.pathname") == "/runs/1"  # never reloaded
            trainer.send_signal(signal.SIGKILL)
            trainer.wait()
            _until(page, lambda: page.inner_text("#run-state").strip() == "STALE", "STALE")
            assert page.locator("#stale-note").is_visible()
            assert not watched.errors
            watched.close()
    finally:
        if trainer.poll() is None:
            trainer.kill()
            trainer.wait()


@pytest.mark.slow
@pytest.mark.e2e
def test_a_study_pages_counts_follow_a_study_run(browser, tmp_path):
    db = tmp_path / "study.db"
    invoke("study", "create", "tiny", *TINY_STUDY, "--report-dir", tmp_path / "report",
           "--db", db, check=True)  # fmt: skip
    import sqlite3

    sqlite3.connect(db).close()
    with serve(db) as served:
        watched = Watched(browser)
        page = watched.page
        page.goto(served.base + "/studies/tiny")
        total = page.locator("#study-live tr[data-key]").count()
        assert total > 4 and page.locator("#study-counts [data-state=DONE]").count() == 0
        runner = subprocess.Popen(
            [sys.executable, "-m", "antmorph", "study", "run", "tiny", "--executor", "serial",
             "--quiet", "--db", str(db)],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
        )  # fmt: skip
        try:
            # some done, the rest still to do: counts that move on a page never reloaded
            _until(page, lambda: 0 < _done(page) < total, "a count between 0 and all")
            assert runner.wait(timeout=WAIT_MS / 1000) == 0, runner.stderr.read()
            _until(page, lambda: _done(page) == total, f"{total} DONE")
            assert page.evaluate("window.location.pathname") == "/studies/tiny"
        finally:
            if runner.poll() is None:
                runner.kill()
                runner.wait()
        page.goto(served.base + "/studies/tiny")  # done: its report, Table 1, on the page
        assert "Table 1" in page.inner_text("main")
        assert not watched.errors
        watched.close()
