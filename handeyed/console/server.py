"""The console's HTTP/WebSocket server: aiohttp on the daemon's own event loop.

The API (docs/console.md) is a thin adapter over the control service, like the Zenoh
queryables: ``GET /api/status``, ``/api/calibration``, ``/api/profiles``; ``POST
/api/control/VERB`` (a JSON body; the same verbs and replies as ``control/VERB`` over Zenoh);
``WS /api/stream`` (:mod:`.stream`); ``GET /api/camera`` (a frame with what the vision found, as
JSON with a base64 JPEG); ``GET /api/prompt/POSE`` (the prompt image, PNG); ``GET
/api/animation/SEGMENT`` (a video segment's animated prompt, JSON with base64 JPEG frames).
The pages are the package's ``static/`` files, served by name from memory: no request names a
path on disk.
Every request passes :class:`~handeyed.console.security.Guard` first.
"""

from __future__ import annotations

import asyncio
import base64
import contextlib
import json
import logging
import time
from importlib import resources
from typing import Any

from aiohttp import WSMsgType, web
from aiohttp.http_exceptions import HttpProcessingError

from handeyed.config import ConsoleConfig, split_listen
from handeyed.console.security import Guard
from handeyed.console.stream import MAX_CLIENTS, Client, ConsoleStream
from handeyed.control import ControlService
from handeyed.errors import ControlRefused
from handeyed.transport.keys import QUERIES
from handeyed.transport.payloads import PayloadError, decode, encode

log = logging.getLogger(__name__)

#: How often calibration events are looked for (s): a profile swapped, a session's progress.
EVENT_PERIOD_S = 0.5
#: Camera frames are measured at most this often (s); requests in between (several pages open)
#: share the last one, so no number of clients makes the vision run more.
CAMERA_PERIOD_S = 0.25
#: The largest request body accepted (bytes): control payloads are small JSON objects.
MAX_BODY_BYTES = 64 * 1024
_TYPES = {".html": "text/html", ".js": "text/javascript", ".css": "text/css",
          ".svg": "image/svg+xml"}  # fmt: skip


def _static_files() -> dict[str, tuple[bytes, str]]:
    """The pages, by file name, with their content type (read once from the package)."""
    files = {}
    for entry in resources.files("handeyed.console").joinpath("static").iterdir():
        suffix = "." + entry.name.rpartition(".")[2]
        if entry.is_file() and suffix in _TYPES:
            files[entry.name] = (entry.read_bytes(), _TYPES[suffix])
    return files


class _OneLineBadRequests(logging.Filter):
    """aiohttp logs a request it cannot parse (no Host, a bad header) with a traceback; the
    client sent junk and got its 400, so the daemon's log says so in one line."""

    def filter(self, record: logging.LogRecord) -> bool:
        exc = record.exc_info[1] if record.exc_info else None
        if isinstance(exc, HttpProcessingError) and not isinstance(exc, web.HTTPException):
            record.msg = f"{record.getMessage()}: {exc.code} {exc.message}".replace("\n", " ")
            record.args = None
            record.exc_info = None
            record.levelno, record.levelname = logging.INFO, "INFO"
        return True


_BAD_REQUESTS = _OneLineBadRequests()


def _error(status: int, reason: str) -> web.Response:
    return web.json_response({"error": reason}, status=status)


class Console:
    """The web console for one daemon: ``await open(control)`` serves it on ``[console]
    listen``; :attr:`sink` is its tap on the stream; ``await close()`` ends it.

    A console that cannot listen (the port is taken) is logged and reported in ``status``
    (``outputs.console.error``); the daemon streams on without it.
    """

    def __init__(self, config: ConsoleConfig) -> None:
        self.config = config
        self.guard = Guard.from_config(config)
        self.stream = ConsoleStream()
        self.control: ControlService | None = None
        self.url = f"http://{config.listen}/"
        self.stream.server = {"url": self.url, "listening": False, "error": None,
                              "token": bool(config.token)}  # fmt: skip
        self._files = _static_files()
        self._runner: web.AppRunner | None = None
        self._events: asyncio.Task[None] | None = None
        self._sockets: set[web.WebSocketResponse] = set()
        self._camera_lock = asyncio.Lock()
        self._shot: tuple[float, dict[str, Any]] | None = None  # (monotonic s, reply)

    @property
    def sink(self) -> ConsoleStream:
        return self.stream

    def __repr__(self) -> str:
        return f"console on {self.config.listen}"

    # --- lifecycle ---------------------------------------------------------------------------

    async def open(self, control: ControlService) -> None:
        self.control = control
        app = web.Application(middlewares=[self._guard], client_max_size=MAX_BODY_BYTES)
        app.add_routes([
            web.get("/", self._page),
            web.get("/static/{name}", self._static),
            web.get("/api/status", self._query),
            web.get("/api/calibration", self._query),
            web.get("/api/profiles", self._query),
            web.post("/api/control/{verb:.+}", self._verb),
            web.get("/api/stream", self._websocket),
            web.get("/api/camera", self._camera),
            web.get("/api/prompt/{pose}", self._prompt),
            web.get("/api/animation/{segment}", self._animation),
        ])  # fmt: skip
        logging.getLogger("aiohttp.server").addFilter(_BAD_REQUESTS)
        runner = web.AppRunner(app, access_log=None, handle_signals=False)
        await runner.setup()
        host, port = split_listen(self.config.listen)
        try:
            await web.TCPSite(runner, host, port).start()
        except OSError as err:
            await runner.cleanup()
            error = f"cannot listen on {self.config.listen}: {err.strerror or err}"
            self.stream.server["error"] = error
            log.error("console.listen: %s (another handeyed? set [console] listen, or "
                      "enabled = false); streaming without the console", error)  # fmt: skip
            return
        self._runner = runner
        self.stream.server["listening"] = True
        self._events = asyncio.ensure_future(self._watch_calibration())
        log.info("console on %s", self.url)

    async def close(self) -> None:
        if self._events is not None:
            self._events.cancel()
            with contextlib.suppress(asyncio.CancelledError):
                await self._events
        for ws in list(self._sockets):
            await ws.close(code=1001, message=b"the daemon is stopping")
        if self._runner is not None:
            await self._runner.cleanup()
            self._runner = None
            self.stream.server["listening"] = False
        logging.getLogger("aiohttp.server").removeFilter(_BAD_REQUESTS)

    async def _watch_calibration(self) -> None:
        """Tell every client when the active calibration or calibration mode changes."""
        assert self.control is not None
        last: Any = None
        while True:
            status = self.control.target.status()
            now = {"calibration": status.get("calibration"),
                   "calibration_mode": status.get("calibration_mode"),
                   "gains": status.get("gains")}  # fmt: skip
            if now != last:
                self.stream.event({"type": "calibration", **now})
                last = now
            await asyncio.sleep(EVENT_PERIOD_S)

    # --- the guard ---------------------------------------------------------------------------

    @web.middleware
    async def _guard(self, request: web.Request, handler: Any) -> web.StreamResponse:
        websocket = request.headers.get("Upgrade", "").lower() == "websocket"
        refusal = self.guard.check(
            method=request.method,
            host=request.headers.get("Host"),
            origin=request.headers.get("Origin"),
            # The pages hold no data: only the API needs the token.
            authorization=request.headers.get("Authorization"),
            query_token=request.query.get("token"),
            websocket=websocket,
        )
        if refusal is not None and (refusal.status != 401 or request.path.startswith("/api/")):
            return _error(refusal.status, refusal.reason)
        try:
            response: web.StreamResponse = await handler(request)
        except web.HTTPException as err:
            return _error(err.status, err.reason)
        return response

    # --- pages -------------------------------------------------------------------------------

    async def _page(self, request: web.Request) -> web.Response:
        return self._file("index.html")

    async def _static(self, request: web.Request) -> web.Response:
        return self._file(request.match_info["name"])

    def _file(self, name: str) -> web.Response:
        found = self._files.get(name)
        if found is None:
            return _error(404, f"no page {name!r}")
        body, content_type = found
        return web.Response(body=body, content_type=content_type,
                            headers={"Cache-Control": "no-cache"})  # fmt: skip

    # --- the API -----------------------------------------------------------------------------

    async def _ask(self, name: str, payload: bytes = b"") -> web.Response:
        assert self.control is not None
        try:
            reply = await self.control.handle(name, payload)
        except ControlRefused as err:
            return _error(409, str(err))
        if isinstance(reply, bytes):  # the calibration file, as it is on disk
            return web.Response(body=reply, content_type="application/json")
        # the Zenoh adapter's encoder: the same bytes, NaN and infinity as null (JSON has none)
        return web.Response(body=encode(reply), content_type="application/json")

    async def _query(self, request: web.Request) -> web.Response:
        return await self._ask(request.path.removeprefix("/api/"))

    async def _verb(self, request: web.Request) -> web.Response:
        assert self.control is not None
        verb = request.match_info["verb"]
        if verb in QUERIES or verb not in self.control.names:
            known = ", ".join(n for n in self.control.names if n not in QUERIES)
            known = known or "none: [control] enabled = false"
            return _error(404, f"unknown request {verb!r} (known: {known})")
        return await self._ask(verb, await request.read())

    async def _camera(self, request: web.Request) -> web.Response:
        calibration = self._calibration_mode()
        async with self._camera_lock:
            shot = self._shot
            if shot is None or time.monotonic() - shot[0] >= CAMERA_PERIOD_S:
                try:
                    report, jpeg = await calibration.preview()
                except ControlRefused as err:
                    return _error(409, str(err))
                reply = {**report, "jpeg": base64.b64encode(jpeg).decode()}
                shot = self._shot = (time.monotonic(), reply)
        return web.json_response(shot[1])

    async def _prompt(self, request: web.Request) -> web.Response:
        calibration = self._calibration_mode()
        try:
            png = await calibration.prompt_png(request.match_info["pose"])
        except ControlRefused as err:
            return _error(404, str(err))
        return web.Response(body=png, content_type="image/png",
                            headers={"Cache-Control": "max-age=3600"})  # fmt: skip

    async def _animation(self, request: web.Request) -> web.Response:
        calibration = self._calibration_mode()
        try:
            animation = await calibration.prompt_animation(request.match_info["segment"])
        except ControlRefused as err:
            return _error(404, str(err))
        reply = {"segment": animation.segment, "view": animation.view, "fps": animation.fps,
                 "duration_s": animation.duration_s, "lead_in_s": animation.lead_in_s,
                 "size": list(animation.size),
                 "frames": [base64.b64encode(f).decode() for f in animation.frames]}  # fmt: skip
        # a repeat's name stays while its motion may differ from one session to the next
        return web.json_response(reply, headers={"Cache-Control": "no-cache"})

    def _calibration_mode(self) -> Any:
        assert self.control is not None
        if self.control.calibration is None:
            raise web.HTTPConflict(reason="calibration mode is not available (it needs [control] "
                                          "enabled and the vision extra)")  # fmt: skip
        return self.control.calibration

    async def _websocket(self, request: web.Request) -> web.StreamResponse:
        if len(self.stream.clients) >= MAX_CLIENTS:
            self.stream.refused += 1
            return _error(503, f"{MAX_CLIENTS} clients are watching already")
        client = Client()
        if "rate_hz" in request.query:
            try:
                client.set_rate(float(request.query["rate_hz"]))
            except ValueError as err:
                return _error(400, str(err))
        ws = web.WebSocketResponse(heartbeat=20.0, max_msg_size=4096)
        await ws.prepare(request)
        self._sockets.add(ws)
        await ws.send_str(self.stream.hello(client))
        self.stream.clients.add(client)
        sender = asyncio.ensure_future(self._send(ws, client))
        try:
            async for msg in ws:
                if msg.type is not WSMsgType.TEXT:
                    continue
                try:
                    body = decode(msg.data, "message")
                    if set(body) != {"rate_hz"}:
                        raise ValueError('expected {"rate_hz": N}')
                    rate = client.set_rate(body["rate_hz"])
                    await ws.send_str(json.dumps({"type": "rate", "rate_hz": rate}))
                except (PayloadError, ValueError) as err:
                    await ws.send_str(json.dumps({"type": "error", "error": str(err)}))
        finally:
            self.stream.clients.discard(client)
            self._sockets.discard(ws)
            sender.cancel()
        return ws

    @staticmethod
    async def _send(ws: web.WebSocketResponse, client: Client) -> None:
        with contextlib.suppress(ConnectionError, RuntimeError):
            while not ws.closed:
                await ws.send_str(await client.queue.get())
                client.sent += 1
