"""The dashboard's web application: pages and live JSON over one read-only database.

Starlette routes, each a plain function run in the server's thread pool (the store's engine
keeps a connection per reading thread); pages are Jinja2 templates with autoescape on, so a
run name, tag, note, study or body name is shown as text, never read as HTML. No route writes:
there is no POST, PUT or DELETE at all, and the database is opened ``mode=ro`` besides.

Security, in one place (:class:`Guard`): with a token, every request (pages, the live JSON, the
static files) must carry it, as ``?token=`` once (answered with a cookie and a redirect to the
same address without it, so it stays out of history and logs) or as that cookie or an
``Authorization: Bearer`` header; without one (loopback only), requests naming another host
are refused, so a web page elsewhere cannot reach the dashboard through DNS rebinding.
"""

from __future__ import annotations

import asyncio
import csv
import hashlib
import hmac
import io
import logging
import math
from collections.abc import Callable, MutableMapping
from concurrent.futures import ThreadPoolExecutor
from datetime import datetime, timezone
from typing import Any
from urllib.parse import urlencode

from jinja2 import Environment, PackageLoader, select_autoescape
from starlette.applications import Starlette
from starlette.exceptions import HTTPException
from starlette.requests import Request
from starlette.responses import HTMLResponse, JSONResponse, RedirectResponse, Response
from starlette.routing import Mount, Route
from starlette.staticfiles import StaticFiles
from starlette.types import ASGIApp, Receive, Scope, Send

from antmorph.api.client import Client
from antmorph.dashboard import reads
from antmorph.store import StoreError
from antmorph.text import duration, run_ref

COOKIE = "antmorph_dashboard"
"""The cookie that carries the token after its first use."""

LOOPBACK_HOSTS = frozenset({"127.0.0.1", "localhost", "::1"})
"""Hosts the dashboard serves without a token (and the only Host headers it then accepts)."""

POLL_MS = {"run": 1000, "runs": 2000, "study": 2000}
"""How often each page asks what changed: a run's curves within 2 s of a commit."""

log = logging.getLogger("antmorph.dashboard")


def needs_token(host: str) -> bool:
    """Any address but loopback serves to a network: a token is required there."""
    return host not in LOOPBACK_HOSTS


# -- rendering ------------------------------------------------------------------------------------


def _when(timestamp: float | None) -> str:
    if not timestamp:
        return "-"
    return datetime.fromtimestamp(timestamp, timezone.utc).strftime("%Y-%m-%d %H:%M:%S UTC")


def _number(value: Any, digits: int = 1) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "-"
    if isinstance(value, int) and not isinstance(value, bool):
        return f"{value:,}"
    return f"{value:,.{digits}f}"


def _percent(value: float | None) -> str:
    return "-" if value is None else f"{100 * value:.0f}%"


def environment() -> Environment:
    env = Environment(
        loader=PackageLoader("antmorph.dashboard", "templates"),
        autoescape=select_autoescape(default=True, default_for_string=True),
        trim_blocks=True,
        lstrip_blocks=True,
    )
    env.filters.update(when=_when, duration=duration, num=_number, percent=_percent)
    return env


# -- security -------------------------------------------------------------------------------------


class Guard:
    """ASGI middleware: the token on every request, the Host header without one, and headers
    that keep the pages from being framed, sniffed or leaking their address."""

    def __init__(self, app: ASGIApp, token: str | None, hosts: frozenset[str] | None) -> None:
        self.app, self.token, self.hosts = app, token, hosts
        self.dashboard: Dashboard | None = None

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        request = Request(scope)
        if self.hosts is not None and _host(request) not in self.hosts:
            await _plain(400, "this dashboard answers on its loopback address only")(
                scope, receive, send
            )
            return
        if self.token is not None:
            given = request.query_params.get("token")
            if given is not None and self._matches(given):
                kept = [(k, v) for k, v in request.query_params.multi_items() if k != "token"]
                target = request.url.path + (f"?{urlencode(kept)}" if kept else "")
                response = RedirectResponse(target, status_code=303)
                response.set_cookie(COOKIE, self.token, httponly=True, samesite="strict", path="/")
                await response(scope, receive, _secured(send))
                return
            bearer = request.headers.get("authorization", "")
            presented = request.cookies.get(COOKIE) or (
                bearer[7:] if bearer.lower().startswith("bearer ") else None
            )
            if presented is None or not self._matches(presented):
                await _plain(
                    401,
                    "a token is required: open the address `antmorph dashboard` printed "
                    "(it ends in ?token=...)",
                )(scope, receive, _secured(send))
                return
        await self.app(scope, receive, _secured(send))

    def _matches(self, given: str) -> bool:
        assert self.token is not None  # asked only where a token is required
        return hmac.compare_digest(given.encode(), self.token.encode())


def _host(request: Request) -> str:
    host = request.headers.get("host", "")
    if host.startswith("["):  # [::1]:8765
        return host[1:].split("]", 1)[0]
    return host.rsplit(":", 1)[0] if host.count(":") == 1 else host


SECURITY_HEADERS = [
    (
        b"content-security-policy",
        b"default-src 'self'; img-src 'self' data: blob:; "
        b"style-src 'self' 'unsafe-inline'; frame-ancestors 'none'; base-uri 'none'; "
        b"form-action 'self'",
    ),
    (b"x-content-type-options", b"nosniff"),
    (b"referrer-policy", b"no-referrer"),
    (b"x-frame-options", b"DENY"),
    (b"cache-control", b"no-store"),
]


def _secured(send: Send) -> Send:
    async def wrapped(message: MutableMapping[str, Any]) -> None:
        if message["type"] == "http.response.start":
            message.setdefault("headers", [])
            message["headers"] = list(message["headers"]) + SECURITY_HEADERS
        await send(message)

    return wrapped


def _plain(status: int, text: str) -> Response:
    return Response(text + "\n", status_code=status, media_type="text/plain")


# -- the application ------------------------------------------------------------------------------


class Dashboard:
    """The pages of one database (``target``: a path or URL, opened read-only). ``database``:
    what the commands shown on the pages name with ``--db`` (None: the default database),
    its password masked.

    Every read runs in one thread of its own (:meth:`served`): a read-only SQLite connection
    belongs to the thread that opened it, and one reader at a time is all a dashboard needs,
    so however many tabs poll, the dashboard takes at most one core from a training run."""

    def __init__(self, target: str | None, database: str | None = None) -> None:
        from antmorph.store.engine import database_url, describe
        from antmorph.text import without_password

        self.target, self.database = target, database
        self.name = without_password(describe(database_url(target)))
        self.env = environment()
        self.reader = ThreadPoolExecutor(max_workers=1, thread_name_prefix="dashboard-reads")
        self._client: Client | None = None

    @property
    def client(self) -> Client:
        """The read-only client, opened in the reader thread on first use."""
        if self._client is None:
            from antmorph.api.client import open as open_database

            self._client = open_database(self.target)
        return self._client

    def served(self, handler: Callable[[Request], Response]):
        """``handler`` as an endpoint whose work runs in the reader thread."""

        async def endpoint(request: Request) -> Response:
            return await asyncio.get_running_loop().run_in_executor(self.reader, handler, request)

        return endpoint

    def close(self) -> None:
        """Close the client in the thread that opened it, then stop that thread."""
        if self._client is not None:
            self.reader.submit(self._client.close).result()
        self.reader.shutdown(wait=True)

    def page(self, name: str, request: Request, status: int = 200, **context: Any) -> Response:
        html = self.env.get_template(name).render(
            request=request,
            database=self.name,
            poll=POLL_MS,
            **context,
        )
        return HTMLResponse(html, status_code=status)

    # -- runs

    def runs_page(self, request: Request) -> Response:
        rows = reads.runs(self.client)
        chosen = _filters(request)
        return self.page(
            "runs.html",
            request,
            rows=reads.filtered(rows, **chosen),
            total=len(rows),
            chosen=chosen,
            choices=reads.choices(rows),
            sorts=list(reads.SORTS),
            title="Runs",
        )

    def runs_fragment(self, request: Request) -> Response:
        """The runs table's body, or 204 when it is what the page already shows (``stamp``)."""
        rows = reads.filtered(reads.runs(self.client), **_filters(request))
        html = self.env.get_template("runs_rows.html").render(rows=rows)
        stamp = hashlib.sha1(html.encode()).hexdigest()[:16]
        if request.query_params.get("stamp") == stamp:
            return Response(status_code=204)
        return JSONResponse({"stamp": stamp, "html": html, "count": len(rows)})

    def runs_json(self, request: Request) -> Response:
        return JSONResponse(reads.filtered(reads.runs(self.client), **_filters(request)))

    def run_page(self, request: Request) -> Response:
        ref = _run(request)
        run = reads.run(self.client, ref, self.database)
        live = reads.curves(self.client, run["id"])
        return self.page("run.html", request, run=run, live=live, title=f"run {run['name']}")

    def run_curves(self, request: Request) -> Response:
        after = _integer(request.query_params.get("after", "-1"), low=-1)
        return JSONResponse(reads.curves(self.client, _run(request), after))

    # -- studies

    def studies_page(self, request: Request) -> Response:
        return self.page(
            "studies.html", request, studies=reads.studies(self.client), title="Studies"
        )

    def study_page(self, request: Request) -> Response:
        study = reads.study(self.client, request.path_params["name"])
        table = None
        if study["done"] and study["run_names"]:
            table = _or_none(
                lambda: reads.table1(self.client, study["protocol"], study["run_names"])
            )
        return self.page(
            "study.html", request, study=study, table=table, title=f"study {study['name']}"
        )

    def study_fragment(self, request: Request) -> Response:
        study = reads.study(self.client, request.path_params["name"])
        html = self.env.get_template("study_live.html").render(study=study)
        stamp = hashlib.sha1(html.encode()).hexdigest()[:16]
        if request.query_params.get("stamp") == stamp:
            return Response(status_code=204)
        return JSONResponse({"stamp": stamp, "html": html, "counts": study["counts"]})

    # -- Table 1, compare, curves

    def table1_page(self, request: Request) -> Response:
        protocols = reads.protocols(self.client)
        protocol = request.query_params.get("protocol") or (protocols[0] if protocols else "")
        study = request.query_params.get("study") or ""
        table, problem = None, None
        if protocol:
            names = reads.study(self.client, study)["run_names"] if study else None
            try:
                table = reads.table1(self.client, protocol, names)
            except (StoreError, ValueError) as error:
                problem = str(error)
        return self.page(
            "table1.html",
            request,
            protocols=protocols,
            protocol=protocol,
            study=study,
            studies=[s["name"] for s in reads.studies(self.client)],
            table=table,
            problem=problem,
            title="Table 1",
        )

    def compare_page(self, request: Request) -> Response:
        protocols = reads.protocols(self.client)
        protocol = request.query_params.get("protocol") or (protocols[0] if protocols else "")
        models = [m for m in request.query_params.getlist("model") if m.strip()]
        labels = sorted({r["label"] for r in reads.runs(self.client)})
        result, problem = None, None
        if len(models) >= 2 and protocol:
            try:
                result = reads.compare(self.client, models, protocol)
            except (StoreError, ValueError) as error:
                problem = str(error)
        elif models:
            problem = "choose at least two models to compare"
        return self.page(
            "compare.html",
            request,
            protocols=protocols,
            protocol=protocol,
            models=models,
            labels=labels,
            result=result,
            problem=problem,
            title="Compare",
        )

    def curves_page(self, request: Request) -> Response:
        chosen = request.query_params.getlist("model")
        data = reads.model_curves(self.client, chosen or None)
        labels = sorted({r["label"] for r in reads.runs(self.client) if not r["external"]})
        query = urlencode([("model", m) for m in chosen])
        return self.page(
            "curves.html",
            request,
            data=data,
            labels=labels,
            chosen=chosen,
            query=query,
            title="Curves",
        )

    def curves_csv(self, request: Request) -> Response:
        data = reads.model_curves(self.client, request.query_params.getlist("model") or None)
        out = io.StringIO()
        writer = csv.writer(out)
        writer.writerow(["model", "generation", "mean", "std", "runs"])
        for model in data["models"]:
            for g, mean, std, n in zip(
                model["generation"], model["mean"], model["std"], model["count"]
            ):
                writer.writerow([model["label"], g, _cell(mean), _cell(std), n])
        return Response(
            out.getvalue(),
            media_type="text/csv",
            headers={"content-disposition": 'attachment; filename="antmorph-curves.csv"'},
        )

    # -- errors

    def not_found(self, request: Request, exc: Exception) -> Response:
        detail = getattr(exc, "detail", None) if isinstance(exc, HTTPException) else str(exc)
        return self.page(
            "error.html",
            request,
            status=404,
            heading="Not found",
            message=detail or "no such page",
            title="not found",
        )

    def refused(self, request: Request, exc: Exception) -> Response:
        from antmorph.store.studies import UnknownStudyError

        if isinstance(exc, LookupError | UnknownStudyError):
            return self.not_found(request, exc)
        return self.page(
            "error.html", request, status=400, heading="Error", message=str(exc), title="error"
        )

    def failed(self, request: Request, exc: Exception) -> Response:
        log.error("dashboard: %s on %s", type(exc).__name__, request.url.path, exc_info=exc)
        return self.page(
            "error.html",
            request,
            status=500,
            heading="Something went wrong",
            message="the dashboard could not read this page; its terminal shows why",
            title="error",
        )


def _cell(value: float | None) -> str:
    return "" if value is None else repr(value)


def _or_none(read):
    try:
        return read()
    except (StoreError, ValueError):
        return None


def _filters(request: Request) -> dict[str, str]:
    q = request.query_params
    return {k: q.get(k, "") for k in ("state", "model", "tag", "study", "q")} | {
        "sort": q.get("sort", "id")
    }


def _integer(text: str, low: int) -> int:
    try:
        value = int(text)
    except ValueError:
        raise HTTPException(400, f"not a number: {text[:40]!r}") from None
    if value < low:
        raise HTTPException(400, f"{value} is below {low}")
    return value


def _run(request: Request) -> int | str:
    try:
        return run_ref(request.path_params["ref"])
    except ValueError as error:
        raise HTTPException(404, str(error)) from None


def make_app(
    target: str | None,
    *,
    token: str | None = None,
    hosts: frozenset[str] | None = LOOPBACK_HOSTS,
    database: str | None = None,
) -> Guard:
    """The dashboard of the database ``target`` names (a path or URL; None: the default one),
    opened read-only. ``token``: required on every request when given; ``hosts``: the Host
    headers accepted (None: any, for a token-guarded server on a network address);
    ``database``: what the pages' commands name with ``--db``. ``.dashboard.close()`` closes
    the database when the server is done."""
    board = Dashboard(target, database)
    pages = {
        "/": board.runs_page,
        "/runs/rows": board.runs_fragment,
        "/runs/{ref}": board.run_page,
        "/api/runs": board.runs_json,
        "/api/runs/{ref}/curves": board.run_curves,
        "/studies": board.studies_page,
        "/studies/{name}": board.study_page,
        "/studies/{name}/live": board.study_fragment,
        "/table1": board.table1_page,
        "/compare": board.compare_page,
        "/curves": board.curves_page,
        "/curves.csv": board.curves_csv,
    }
    routes = [
        *(Route(path, board.served(handler)) for path, handler in pages.items()),
        Mount("/static", StaticFiles(packages=[("antmorph.dashboard", "static")]), name="static"),
    ]
    app = Starlette(
        routes=routes,
        exception_handlers={
            404: board.not_found,
            StoreError: board.refused,
            ValueError: board.refused,
            Exception: board.failed,
        },
    )
    guard = Guard(app, token, hosts)
    guard.dashboard = board
    return guard


def started(host: str, port: int, token: str | None) -> str:
    """The address to open, with the token where one is needed."""
    shown = f"[{host}]" if ":" in host else host
    return f"http://{shown}:{port}/" + (f"?token={token}" if token else "")
