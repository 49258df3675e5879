"""``animat dashboard``'s server: Bokeh's (Tornado) server on one port, one page a browser tab."""

from __future__ import annotations

import errno
import json
import logging
import sys
from contextlib import nullcontext
from pathlib import Path

import zenoh

from coordinator.dashboard.follow import Follower
from coordinator.dashboard.state import Board, directory_kind
from shared import zenoh_config

LOOPBACK = ("127.0.0.1", "localhost", "::1")


def network_of(directories: list[str]) -> tuple[list[str], str] | None:
    """(connect endpoints, namespace) a running run among ``directories`` records in its
    endpoint.json, for a dashboard given no zenoh flags; None if none does."""
    for d in directories:
        path = Path(d) / "endpoint.json"
        try:
            doc = json.loads(path.read_text())
            return list(doc["connect"]), str(doc["namespace"])
        except (OSError, ValueError, KeyError, TypeError):
            continue
    return None


def serve(
    directories: list[str],
    config: zenoh.Config | None,
    namespace: str,
    network: str,
    host: str = "127.0.0.1",
    port: int = 8050,
    ros: str = "bridge",
) -> int:
    """Serve the page on ``host``:``port`` until interrupted, from the zenoh network of ``config``
    (None: no network) and ``directories`` (run or experiment directories). A port in use, or a
    network not reached in 5 s: a ValueError in one line."""
    from bokeh.application import Application
    from bokeh.application.handlers.function import FunctionHandler
    from bokeh.server.server import Server

    from coordinator.dashboard.page import build

    board = Board(network)
    for d in directories:
        directory_kind(d)  # before anything: a directory that is neither is named
    origins = (
        [f"{h}:{port}" for h in {"127.0.0.1", "localhost", host} if ":" not in h]
        if host in LOOPBACK
        else ["*"]
    )
    if host not in LOOPBACK:
        logging.getLogger("bokeh.server.util").setLevel(
            logging.ERROR
        )  # its own wildcard warning: ours says it
        print(
            f"animat: dashboard: warning: listening on {host}: anyone who reaches port {port} sees the runs",
            file=sys.stderr,
        )
    try:
        server = Server(
            {"/": Application(FunctionHandler(lambda doc: build(doc, board)))},
            address=host,
            port=port,
            allow_websocket_origin=origins,
            num_procs=1,
            # a closed page's document (and its redraws) goes within ~2 s, not Bokeh's default 15-30 s
            check_unused_sessions_milliseconds=1000,
            unused_session_lifetime_milliseconds=1000,
        )
    except OSError as exc:
        if exc.errno == errno.EADDRINUSE:
            raise ValueError(f"port {port} on {host} is in use: choose another with --port") from None
        raise
    with zenoh_config.open_session(config, wait=5, what="dashboard") if config else nullcontext() as session:
        follower = Follower(board, session, namespace, directories, ros)
        follower.start()
        try:
            _run(server, host, port)
        finally:
            server.stop()
            follower.close()
    return 0


def _run(server, host: str, port: int) -> None:
    """Print the URL and serve until interrupted."""
    server.start()
    shown = f"[{host}]" if ":" in host else host
    print(f"animat dashboard: http://{shown}:{port}/ (read-only; Ctrl-C stops it)", flush=True)
    server.io_loop.start()
