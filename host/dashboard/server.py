"""The dashboard's web server: the page, its JSON requests and its WebSocket (Starlette on uvicorn).

Routes (every one but the static files checked by host.dashboard.guard):

- GET /?token=T: the page (static/index.html); GET /static/...: its script, style and uPlot.
- GET /api/state: everything the page shows (info, parameters, status, events).
- GET /api/param/NAME: PARAM_GET on the board (the value it holds, read back).
- POST /api/param {name, value}: set; answers {ok, applied} or {ok: false, status, reason, kept}.
- POST /api/arm, /api/disarm, /api/reference {r}, /api/record/start {format, name},
  /api/record/stop: answers {ok, ...} or {ok: false, reason}.
- WS /ws?token=T: the stream. The server sends {"type": "update", "n", rows, events, status,
  [params]} every TICK_S; the page answers each with {"type": "alive", "n"}, its life sign,
  which the session relays to the board as the heartbeat (host.dashboard.session).

A refused request (token, Origin, Host) is answered 403 with {"ok": false, "reason"}; a request
the board refuses is answered 200 with the board's reason, so the page can show it.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import math
import signal
import socket
import threading
from importlib import resources
from pathlib import Path

from kappa.codegen.errors import KappaError
from kappa.host.dashboard.guard import Guard
from kappa.host.dashboard.session import BoardSession

TICK_S = 1.0 / 30.0           # updates to each page (and life signs asked of it) per second
REQUEST_TIMEOUT_S = 30.0      # the longest a page's request waits for the board thread
INITIAL_ROWS_S = 10.0         # board seconds of rows a page gets when it connects


def static_dir() -> Path:
    return Path(str(resources.files("kappa.host.dashboard") / "static"))


def _finite(obj):
    """JSON-safe: NaN and infinities (which JSON cannot carry) become null."""
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: _finite(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [_finite(v) for v in obj]
    return obj


def dumps(obj) -> str:
    return json.dumps(_finite(obj), allow_nan=False, separators=(",", ":"))


def create_app(session: BoardSession, guard: Guard):
    """The Starlette application of one dashboard."""
    from starlette.applications import Starlette
    from starlette.requests import Request
    from starlette.responses import HTMLResponse, JSONResponse, Response
    from starlette.routing import Mount, Route, WebSocketRoute
    from starlette.staticfiles import StaticFiles
    from starlette.websockets import WebSocket, WebSocketDisconnect

    def json_response(obj, status: int = 200) -> Response:
        return Response(dumps(obj), status_code=status, media_type="application/json",
                        headers={"Cache-Control": "no-store"})

    def refused(reason: str, status: int = 403) -> Response:
        return json_response({"ok": False, "reason": reason}, status)

    async def in_thread(fn, *args):
        return await asyncio.wait_for(asyncio.to_thread(fn, *args), REQUEST_TIMEOUT_S)

    async def body(request: Request) -> dict:
        try:
            data = json.loads(await request.body() or b"{}")
        except ValueError:
            raise _BadRequest("the request body is not JSON") from None
        if not isinstance(data, dict):
            raise _BadRequest("the request body must be a JSON object")
        return data

    async def index(request: Request) -> Response:
        why = guard.read_refusal(request.headers, request.query_params.get("token"))
        if why:
            return HTMLResponse(f"<!doctype html><title>kappa dashboard</title><p>{_html(why)}.</p>", 403)
        html = (static_dir() / "index.html").read_text()
        return HTMLResponse(html, headers={"Cache-Control": "no-store", "X-Frame-Options": "DENY",
                                           "Content-Security-Policy":
                                               guard.content_security_policy(request.headers.get("host", "")),
                                           "Referrer-Policy": "no-referrer"})

    def reader(handler):
        async def wrapped(request: Request) -> Response:
            why = guard.read_refusal(request.headers, request.query_params.get("token"))
            if why:
                return refused(why)
            return await _answer(handler, request)
        return wrapped

    def changer(handler):
        async def wrapped(request: Request) -> Response:
            why = guard.change_refusal(request.headers)
            if why:
                return refused(why)
            return await _answer(handler, request)
        return wrapped

    async def _answer(handler, request: Request) -> Response:
        try:
            return json_response(await handler(request))
        except _BadRequest as exc:
            return refused(str(exc), 400)
        except (KappaError, ValueError, OSError) as exc:      # the board's refusal or a failed link
            return json_response({"ok": False, "reason": str(exc), "status": getattr(exc, "status", None)})
        except asyncio.TimeoutError:
            return json_response({"ok": False, "reason": f"no answer from the board thread in {REQUEST_TIMEOUT_S:g} s"})

    async def state(request: Request) -> dict:
        _, events = session.events.since(0)
        return {"ok": True, "info": session.info(), "params": session.params(), "status": session.status(),
                "events": events}

    async def read_param(request: Request) -> dict:
        name = request.path_params["name"]
        return {"ok": True, "name": name, "value": await in_thread(session.read_param, name)}

    async def set_param(request: Request) -> dict:
        data = await body(request)
        name, value = data.get("name"), data.get("value")
        if not isinstance(name, str) or isinstance(value, bool) or not isinstance(value, (int, float, str)):
            raise _BadRequest("a parameter set is {\"name\": NAME, \"value\": NUMBER}")
        try:
            number = float(value)
        except ValueError:
            raise _BadRequest(f"{value!r} is not a number") from None
        return await in_thread(session.set_param, name, number)

    async def arm(request: Request) -> dict:
        await in_thread(session.arm)
        return {"ok": True, "armed": True}

    async def disarm(request: Request) -> dict:
        await in_thread(session.disarm)
        return {"ok": True, "armed": False}

    async def reference(request: Request) -> dict:
        data = await body(request)
        r = data.get("r")
        if isinstance(r, bool) or not isinstance(r, (int, float)) or not math.isfinite(r):
            raise _BadRequest("a streamed reference is {\"r\": NUMBER} in rad")
        await in_thread(session.reference, float(r))
        return {"ok": True, "r": float(r)}

    async def record_start(request: Request) -> dict:
        data = await body(request)
        if session.recordings is None:
            raise _BadRequest("this dashboard was started without a folder for recordings")
        fmt, name = str(data.get("format", "mcap")).lower(), data.get("name") or None
        armed = session.armed
        status = await in_thread(session.call, lambda board: session.recordings.start(board, fmt, name, armed))
        return {"ok": True, **status}

    async def record_stop(request: Request) -> dict:
        if session.recordings is None:
            raise _BadRequest("this dashboard was started without a folder for recordings")
        summary = await in_thread(session.call, lambda board: session.recordings.stop(), False)
        return {"ok": True, **summary}

    async def stream(websocket: WebSocket) -> None:
        why = guard.change_refusal(websocket.headers, websocket.query_params.get("token"))
        if why:
            await websocket.close(code=1008, reason=why[:120])
            return
        await websocket.accept()
        session.page_opened()
        sender = None
        try:
            t_ms = session.latest.get("t_ms")
            cursor, rows = session.rows_since(0)
            if t_ms is not None:
                rows = [r for r in rows if r["t"] >= t_ms / 1000.0 - INITIAL_ROWS_S]
            event_cursor, events = session.events.since(0)
            await websocket.send_text(dumps({"type": "hello", "info": session.info(), "params": session.params(),
                                             "status": session.status(), "rows": rows, "events": events}))
            answered = asyncio.Event()
            answered.set()
            sender = asyncio.create_task(_send_updates(websocket, cursor, event_cursor, answered))
            while True:
                message = await websocket.receive_text()
                try:
                    kind = json.loads(message).get("type")
                except (ValueError, AttributeError):
                    continue
                if kind == "alive":
                    session.page_alive()
                    answered.set()
        except WebSocketDisconnect:
            pass
        finally:
            if sender is not None:
                sender.cancel()
            session.page_closed()

    async def _send_updates(websocket: WebSocket, cursor: int, event_cursor: int, answered: asyncio.Event) -> None:
        """An update every TICK_S, but never before the page answered the one before: a page
        that falls behind gets fewer updates (each with all the rows since), not a queue."""
        loop = asyncio.get_running_loop()
        n, version, due = 0, session.params_version, loop.time()
        try:
            while True:
                due += TICK_S
                await asyncio.sleep(max(0.0, due - loop.time()))
                await answered.wait()
                answered.clear()
                due = max(due, loop.time() - TICK_S)      # after a wait: no burst to catch up
                n += 1
                cursor, rows = session.rows_since(cursor)
                event_cursor, events = session.events.since(event_cursor)
                update = {"type": "update", "n": n, "rows": rows, "events": events, "status": session.status()}
                if session.params_version != version:
                    version = session.params_version
                    update["params"] = session.params()
                await websocket.send_text(dumps(update))
        except (WebSocketDisconnect, RuntimeError, OSError):
            return            # the receive loop sees the close

    routes = [
        Route("/", index),
        Route("/api/state", reader(state)),
        Route("/api/param/{name}", reader(read_param)),
        Route("/api/param", changer(set_param), methods=["POST"]),
        Route("/api/arm", changer(arm), methods=["POST"]),
        Route("/api/disarm", changer(disarm), methods=["POST"]),
        Route("/api/reference", changer(reference), methods=["POST"]),
        Route("/api/record/start", changer(record_start), methods=["POST"]),
        Route("/api/record/stop", changer(record_stop), methods=["POST"]),
        WebSocketRoute("/ws", stream),
        Mount("/static", StaticFiles(directory=static_dir()), name="static"),
    ]
    app = Starlette(routes=routes)
    return _HostCheck(app, guard)


class _BadRequest(Exception):
    """A request the server cannot read (400)."""


def _html(text: str) -> str:
    import html

    return html.escape(text)


class _HostCheck:
    """ASGI wrapper: a request whose Host header is not the dashboard's gets 421 (a rebound DNS
    name), before any route sees it."""

    def __init__(self, app, guard: Guard) -> None:
        self.app, self.guard = app, guard

    async def __call__(self, scope, receive, send) -> None:
        if scope["type"] in ("http", "websocket"):
            headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope.get("headers", [])}
            why = self.guard.host_refusal(headers)
            if why:
                if scope["type"] == "websocket":
                    await send({"type": "websocket.close", "code": 1008, "reason": why[:120]})
                    return
                payload = dumps({"ok": False, "reason": why}).encode()
                await send({"type": "http.response.start", "status": 421,
                            "headers": [(b"content-type", b"application/json"),
                                        (b"content-length", str(len(payload)).encode())]})
                await send({"type": "http.response.body", "body": payload})
                return
        await self.app(scope, receive, send)


def bind(host: str, port: int) -> socket.socket:
    """A listening socket on host:port (0: any free port), refused in one line if taken."""
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        raise KappaError(f"cannot listen on {host}:{port}: {exc.strerror or exc}") from None
    sock.listen(128)
    sock.set_inheritable(True)
    return sock


def _server_class():
    import uvicorn

    class Server(uvicorn.Server):
        """uvicorn's server, but Ctrl-C and SIGTERM only stop it: uvicorn raises the signal again
        after its shutdown, which would end the process before the dashboard disarms the board,
        finishes a recording and closes the link (Dashboard.run_forever's `finally`)."""

        @contextlib.contextmanager
        def capture_signals(self):
            if threading.current_thread() is not threading.main_thread():
                yield
                return
            previous = {sig: signal.signal(sig, self.handle_exit) for sig in (signal.SIGINT, signal.SIGTERM)}
            try:
                yield
            finally:
                for sig, handler in previous.items():
                    signal.signal(sig, handler)

    return Server


def _Server(config):  # noqa: N802: a class made on first use (uvicorn is imported lazily)
    return _server_class()(config)


class DashboardServer:
    """uvicorn serving `create_app(session, guard)` on an already bound socket; `run()` in this
    thread (Ctrl-C and SIGTERM stop it when that is the main thread) or `start()` in a thread."""

    def __init__(self, session: BoardSession, guard: Guard, sock: socket.socket) -> None:
        import uvicorn

        self.session, self.guard, self.sock = session, guard, sock
        config = uvicorn.Config(create_app(session, guard), log_level="warning", access_log=False, lifespan="off",
                                ws="websockets-sansio", ws_ping_interval=5.0, ws_ping_timeout=10.0,
                                ws_per_message_deflate=False, timeout_graceful_shutdown=2)
        self.server = _Server(config)
        self._thread: threading.Thread | None = None

    def run(self) -> None:
        self.server.run(sockets=[self.sock])

    def start(self, timeout_s: float = 10.0) -> "DashboardServer":
        import time

        self._thread = threading.Thread(target=self.run, name="kappa-dashboard-http", daemon=True)
        self._thread.start()
        deadline = time.monotonic() + timeout_s
        while not self.server.started:
            if time.monotonic() > deadline or not self._thread.is_alive():
                raise KappaError("the dashboard's web server did not start")
            time.sleep(0.02)
        return self

    def stop(self, timeout_s: float = 5.0) -> None:
        self.server.should_exit = True
        if self._thread is not None:
            self._thread.join(timeout_s)
        self.sock.close()
