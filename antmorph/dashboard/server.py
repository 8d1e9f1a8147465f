"""Bind the dashboard's address and serve it with uvicorn until Ctrl-C.

The socket is bound here, before uvicorn starts, so that an address in use or not this
machine's is one ``error:`` line (uvicorn would log it and exit), and ``--port 0`` takes a
free port whose number is printed.
"""

from __future__ import annotations

import secrets
import socket
from collections.abc import Callable

from antmorph.dashboard.app import LOOPBACK_HOSTS, make_app, needs_token, started


def new_token() -> str:
    return secrets.token_urlsafe(18)


def bind(host: str, port: int) -> socket.socket:
    """A listening socket on ``host:port``; OSError naming the address if it cannot be had."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError as error:
        sock.close()
        raise OSError(
            error.errno, f"cannot listen on {host}:{port}: {error.strerror or error}"
        ) from None
    sock.listen(128)
    sock.set_inheritable(True)
    return sock


def serve(
    target: str | None,
    host: str,
    port: int,
    token: str | None,
    database: str | None,
    say: Callable[[str], None],
) -> None:
    """Serve the database ``target`` names (read-only) on ``host:port`` until interrupted;
    ``say`` prints the address (with the token where one is needed) once it is bound."""
    import uvicorn

    sock = bind(host, port)
    port = sock.getsockname()[1]
    hosts = None if needs_token(host) else LOOPBACK_HOSTS
    app = make_app(target, token=token, hosts=hosts, database=database)
    config = uvicorn.Config(
        app, log_level="warning", access_log=False, lifespan="off", server_header=False
    )
    say(started(host, port, token))
    try:
        uvicorn.Server(config).run(sockets=[sock])
    finally:
        assert app.dashboard is not None  # make_app sets it
        app.dashboard.close()
        sock.close()
