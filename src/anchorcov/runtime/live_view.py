"""The live viewer of ``anchorcov launch --view``: the viewer's page, and the world's states over a
websocket as the run goes.

The world process (``anchorcov world --view-lines``) prints one JSON line per recorded state on
its stdout (:func:`state_line`, from the engine's :class:`~anchorcov.sim.engine.Recorder`: the
truth it records, the cost H(t) and H*(t) it measures, the (r, θ) each robot reported); the
launcher passes each to :meth:`LiveView.publish`. :class:`LiveView` is a ``websockets`` server
(its threaded, synchronous API) on one port: ``GET /`` is the page (:mod:`anchorcov.viewer`, in
live mode), ``/ws`` the websocket, which sends every state so far, then each new one, then the
run's summary. It binds loopback unless told otherwise. With a token (``launch --key-file``
makes one and prints it once), both need ``?token=…``, compared in constant time. Against
other sites' pages in the user's browser: the websocket takes only its own page's origin (or a
client that sends none), and on loopback the ``Host`` header must name loopback (a DNS
rebinding page names its own host).
"""

from __future__ import annotations

import errno
import hmac
import ipaddress
import json
import re
import socket
import threading
from collections.abc import Callable, Mapping
from typing import Any
from urllib.parse import parse_qs, urlsplit

import numpy as np

__all__ = ["LiveView", "LiveViewError", "is_loopback", "state_line"]

#: Seconds :meth:`LiveView.close` gives open pages to receive the run's end.
_FLUSH_S = 2.0


class LiveViewError(RuntimeError):
    """The live view cannot start (its port is taken, its host unknown): one line."""


def is_loopback(host: str) -> bool:
    """Whether ``host`` names this machine only (``localhost``, 127.0.0.0/8, ``::1``)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def state_line(record: Any, initial: np.ndarray, heard_age: list[float | None], dt: float) -> str:
    """The world's latest recorded state as one JSON line, ``{"state": row}``
    (:func:`anchorcov.viewer.data.live_row`): ``record`` is the world's
    :class:`~anchorcov.sim.engine.Recorder` (the state is its last snapshot; the (r, θ) that
    led to it its last step's report, ``initial`` (N, 2) before any step, and so the
    workspace centres, none before the first step) and ``heard_age`` how long ago the world
    last heard each robot."""
    from ..viewer.data import live_row

    k = len(record.positions) - 1
    boundary = record.boundaries[-1] if record.boundaries else initial
    rounds = record.rounds_used[-1] if record.rounds_used else 0
    row = live_row(
        k,
        dt,
        record.positions[-1],
        record.headings[-1],
        record.anchors[-1],
        record.costs[-1],
        record.optima[-1],
        boundary,
        rounds,
        heard_age,
        record.last_centres(),
    )
    return json.dumps({"state": row}, separators=(",", ":"))


def _bind(host: str, port: int) -> socket.socket:
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    try:
        return socket.create_server((host, port), family=family, backlog=64)
    except OSError as exc:
        if exc.errno == errno.EADDRINUSE:
            raise LiveViewError(
                f"--port: {host}:{port} is in use; allowed: a free port, or --port 0 for any free "
                "one"
            ) from None
        raise LiveViewError(
            f"--host: cannot listen on {host}:{port} ({exc.strerror or exc}); allowed: an "
            "address of this machine, e.g. 127.0.0.1"
        ) from None


class LiveView:
    """The live page and its websocket on ``host:port`` (port 0: any free one), serving
    ``page`` (the viewer's HTML) from a thread of its own once :meth:`start` is called.
    :meth:`publish` takes each state line of the world, :meth:`end` the summary; :meth:`close`
    lets the open pages receive what is left, then stops. Raises :class:`LiveViewError` when the
    port cannot be bound."""

    def __init__(self, page: str, host: str = "127.0.0.1", port: int = 0, token: str | None = None):
        self.host = host
        self.token = token
        self._page = page.encode("utf-8")
        self._sock = _bind(host, port)
        self.port = int(self._sock.getsockname()[1])
        self._cv = threading.Condition()
        self._rows: list[str] = []  # each state, JSON
        self._end: str | None = None
        self._closing = False
        self._open = 0
        self._server: Any = None
        self._thread: threading.Thread | None = None
        hosts = {f"127.0.0.1:{self.port}", f"localhost:{self.port}", f"[::1]:{self.port}"}
        self._hosts = hosts | {f"{host}:{self.port}"} if is_loopback(host) else None

    @property
    def url(self) -> str:
        """The page's address, with the token when there is one."""
        shown = "127.0.0.1" if self.host in ("0.0.0.0", "") else self.host
        shown = f"[{shown}]" if ":" in shown else shown
        query = f"?token={self.token}" if self.token else ""
        return f"http://{shown}:{self.port}/{query}"

    def start(self) -> None:
        """Serve from a daemon thread (``websockets.sync.server``)."""
        from websockets.sync.server import serve

        port = self.port
        self._server = serve(
            self._handler,
            sock=self._sock,
            process_request=self._request,
            # The page's own origin (any host name on this port: the Host check and the token
            # guard the rest), or no Origin at all (a script, not a page).
            origins=[re.compile(rf"https?://[^/]+:{port}"), None],
            compression=None,
            max_size=2**16,
        )
        self._thread = threading.Thread(
            target=self._server.serve_forever, name="live-view", daemon=True
        )
        self._thread.start()

    # -- the run's side ------------------------------------------------------------------------

    def publish_line(self, line: str) -> None:
        """One state line of the world (:func:`state_line`); other lines are ignored."""
        text = line.strip()
        if not text.startswith('{"state":'):
            return
        try:
            row = json.loads(text)["state"]
        except (ValueError, KeyError, TypeError):
            return
        self.publish(row)

    def publish(self, row: Mapping[str, Any]) -> None:
        """Send one state to every open page (and keep it for those that open later)."""
        text = json.dumps(row, separators=(",", ":"), allow_nan=False)
        with self._cv:
            self._rows.append(text)
            self._cv.notify_all()

    def end(self, summary: Mapping[str, Any]) -> None:
        """The run is over: its summary goes to every page, after the states."""
        text = json.dumps({"type": "end", "summary": summary}, separators=(",", ":"), default=str)
        with self._cv:
            self._end = text
            self._cv.notify_all()

    def close(self, flush_s: float = _FLUSH_S) -> None:
        """Give the open pages up to ``flush_s`` to receive the rest, then stop serving."""
        with self._cv:
            self._cv.wait_for(lambda: self._open == 0, timeout=flush_s if self._end else 0.0)
            self._closing = True
            self._cv.notify_all()
        if self._server is not None:
            self._server.shutdown()
        else:
            self._sock.close()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    # -- the pages' side -----------------------------------------------------------------------

    def _forbidden(self, request: Any) -> str | None:
        if self._hosts is not None and request.headers.get("Host") not in self._hosts:
            return "this live view answers only to its loopback address"
        if self.token is not None:
            query = parse_qs(urlsplit(request.path).query)
            given = (query.get("token") or [""])[0]
            if not hmac.compare_digest(given.encode(), self.token.encode()):
                return "this live view needs its token (the launch printed it)"
        return None

    def _request(self, connection: Any, request: Any) -> Any:
        from websockets.datastructures import Headers
        from websockets.http11 import Response

        why = self._forbidden(request)
        if why is not None:
            return connection.respond(403, why + "\n")
        path = urlsplit(request.path).path
        if path == "/ws":
            return None  # the websocket handshake goes on
        if path in ("/", "/index.html"):
            headers = Headers(
                [
                    ("Content-Type", "text/html; charset=utf-8"),
                    ("Content-Length", str(len(self._page))),
                    ("Cache-Control", "no-store"),
                    ("X-Content-Type-Options", "nosniff"),
                ]
            )
            return Response(200, "OK", headers, self._page)
        return connection.respond(404, "not found: the live view serves / and /ws\n")

    def _handler(self, connection: Any) -> None:
        """One page: every state so far in one message, then each batch as it comes, then the
        end; the connection is this thread's alone, so sends never interleave."""
        from websockets.exceptions import ConnectionClosed

        sent = 0
        with self._cv:
            self._open += 1
        try:
            while True:
                with self._cv:
                    while not (self._closing or len(self._rows) > sent or self._end is not None):
                        self._cv.wait(timeout=1.0)
                    if self._closing:
                        return
                    rows = self._rows[sent:]
                    end = self._end if not rows else None
                if rows:
                    connection.send('{"type":"states","rows":[' + ",".join(rows) + "]}")
                    sent += len(rows)
                elif end is not None:
                    connection.send(end)
                    connection.close()
                    return
        except ConnectionClosed:
            return
        finally:
            with self._cv:
                self._open -= 1
                self._cv.notify_all()


def run_with_view(view: LiveView, run: Callable[[], dict[str, Any]]) -> dict[str, Any]:
    """``run()`` with ``view`` serving: its summary sent to the pages at the end; the view
    closed whatever happens."""
    view.start()
    try:
        summary = run()
        view.end(summary)
        return summary
    finally:
        view.close()
