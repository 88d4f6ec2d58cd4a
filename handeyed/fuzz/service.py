"""Fuzz targets for what clients send a running daemon: control payloads through the control
service, and HTTP requests to the web console.

Both run a real daemon in this process (:func:`handeyed.compose.build_daemon`): the emulated
glove on the event loop (``virtual``), an embedded Zenoh peer on a free loopback port, calibration
mode with the synthetic camera, profiles and sessions in the target's work directory, and for
the console its HTTP server on a free loopback port with a token.

Control input: the request name, a newline, the payload bytes. Oracle: ``handle`` replies (a
JSON-able object or the calibration file's bytes) or raises :class:`ControlRefused` with a
one-line reason, within :data:`REPLY_TIMEOUT_S`; the daemon logs no traceback and keeps streaming
(records keep arriving, checked every :data:`STREAM_CHECK_EVERY` inputs and at the end).
``calibrate/capture`` and ``calibrate/redo`` are left out: a valid one waits up to two minutes
for the hand to hold a pose, which is their point, not a parser's.

Console input: a JSON object ``{"method", "path", "headers": [[name, value], …], "body"}``
(body as Latin-1 text), sent as one well-framed HTTP/1.1 request over a real socket; or
``{"ws": [message, …]}``, text messages sent on one ``WS /api/stream`` connection. Oracle: a
response arrives, never a 5xx; an API refusal is JSON ``{"error": …}`` (aiohttp's own 400 for a
request it cannot parse is plain text, also a refusal); every WebSocket message is answered
with ``{"type": "rate"}`` or ``{"type": "error"}`` and the connection stays open (a message
over the console's 4096-byte limit may close it, with code 1009); the daemon keeps streaming.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import random
import shutil
import socket
from pathlib import Path
from typing import Any

from handeyed.errors import ControlRefused
from handeyed.fuzz.core import Broken, Target
from handeyed.fuzz.mutate import BOUNDARY_STRINGS, Mutator, json_text, mutate_tree

#: A request without a reply after this long is a failure (seconds).
REPLY_TIMEOUT_S = 10.0
#: Inputs between two checks that records still flow.
STREAM_CHECK_EVERY = 200
#: The console's token in the fuzzed daemon (every API request must carry it).
TOKEN = "fuzz-token-0123456789"
#: The loggers whose tracebacks fail an input: the daemon's and its HTTP server's.
_LOGGERS = ("handeyed", "aiohttp")
#: Profiles the fuzzed requests may switch to, trim and delete (copies of the generic one).
FUZZ_PROFILES = ("fuzz-a", "fuzz-b")


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port: int = s.getsockname()[1]
        return port


class _Tracebacks(logging.Handler):
    """Counts log records that carry a traceback, and keeps the daemon's log off stderr."""

    def __init__(self) -> None:
        super().__init__(logging.DEBUG)
        self.count = 0
        self.last = ""

    def emit(self, record: logging.LogRecord) -> None:
        if record.exc_info:
            self.count += 1
            self.last = f"{record.name}: {record.getMessage()}"


class _DaemonHost:
    """A real daemon on a private event loop, driven by ``run(coro)`` from the fuzz thread."""

    def __init__(self, workdir: Path, *, console: bool) -> None:
        from handeyed.compose import EmulateSpec, build_daemon
        from handeyed.config import (
            CalibrationConfig,
            Config,
            ConsoleConfig,
            ControlConfig,
            GloveConfig,
            ZenohConfig,
            validate,
        )
        from handeyed.profile.store import shipped_generic_path

        profiles = workdir / "profiles"
        profiles.mkdir()
        for name in FUZZ_PROFILES:
            generic = json.loads(shipped_generic_path("cg2-22", 8).read_text())
            (profiles / f"{name}.json").write_text(json.dumps({**generic, "id": name}))
        self.console_port = _free_port()
        config = validate(Config(
            glove=GloveConfig(interface="virtual", port="emulated", reply_timeout_s=0.5),
            calibration=CalibrationConfig(profile_dir=str(profiles), watch=False),
            zenoh=ZenohConfig(listen=(f"tcp/127.0.0.1:{_free_port()}",)),
            control=ControlConfig(enabled=True),
            console=ConsoleConfig(enabled=console, listen=f"127.0.0.1:{self.console_port}",
                                  token=TOKEN),
        ), source="fuzz")  # fmt: skip
        self.log = _Tracebacks()
        self._loggers = [logging.getLogger(name) for name in _LOGGERS]
        self._saved = [(lg.handlers[:], lg.propagate, lg.level) for lg in self._loggers]
        for logger in self._loggers:
            logger.handlers[:] = [self.log]
            logger.propagate = False
            logger.setLevel(logging.INFO)
        self.loop = asyncio.new_event_loop()
        self.daemon = build_daemon(config, emulate=EmulateSpec("cg2-22", seed=0),
                                   install_signal_handlers=False)  # fmt: skip
        self.task = self.loop.create_task(self.daemon.run())
        self.run(self._started())

    async def _started(self) -> None:
        started = asyncio.ensure_future(self.daemon.started.wait())
        await asyncio.wait([started, self.task], timeout=30, return_when=asyncio.FIRST_COMPLETED)
        if not started.done():
            started.cancel()
            raise RuntimeError("the fuzzed daemon did not start within 30 s")

    def run(self, coro: Any) -> Any:
        return self.loop.run_until_complete(coro)

    def check_alive(self, tracebacks_before: int) -> None:
        if self.task.done():
            raise Broken(f"the daemon stopped: {self.task.exception() or 'exited'}")
        if self.log.count > tracebacks_before:
            raise Broken(f"the daemon logged a traceback: {self.log.last}")

    def check_streaming(self) -> None:
        """Records still arrive (up to 10 s of loop time for 5 more)."""

        async def more() -> bool:
            start = self.daemon.status().get("frames", 0)
            for _ in range(200):
                await asyncio.sleep(0.05)
                if self.daemon.status().get("frames", 0) >= start + 5:
                    return True
            return False

        if not self.run(more()):
            raise Broken(f"the daemon stopped streaming: {self.daemon.status().get('state')}")

    def close(self) -> None:
        try:
            self.daemon.request_exit()
            with contextlib.suppress(Exception):
                self.run(asyncio.wait_for(self.task, 15))
        finally:
            self.loop.close()
            for logger, (handlers, propagate, level) in zip(self._loggers, self._saved,
                                                            strict=True):  # fmt: skip
                logger.handlers[:] = handlers
                logger.propagate = propagate
                logger.setLevel(level)


# --- control ---------------------------------------------------------------------------------

_CONTROL_SEEDS: dict[str, tuple[Any, ...]] = {
    "status": (None,),
    "calibration": (None,),
    "profiles": (None,),
    "reload": (None, {}),
    "gain": ({"joint": "index_mcp", "gain": 1.2}, {"joint": "thumb_ip", "gain": 0.8, "save": True},
             {"joint": "wrist_yaw", "gain": 10.0, "save": False}),
    "profile": ({"name": "fuzz-a"}, {"name": "generic"}, {"name": "fuzz-b"}),
    "profile/delete": ({"name": "fuzz-b"}, {"name": "nobody"}),
    "calibrate/start": ({"subject": "fuzz", "quick": True}, {"subject": "fuzz", "resume": True,
                                                             "hand_length_mm": 190},
                        {"subject": "fuzz", "video": True, "segments": 1}),
    "calibrate/fit": ({"plot": False}, {}),
    "calibrate/activate": ({},),
    "calibrate/cancel": ({},),
}  # fmt: skip


class ControlTarget(Target):
    name = "control"
    doc = "control payloads through ControlService.handle on a real daemon: ControlRefused"
    share = 1.0

    def open(self, workdir: Path) -> None:
        super().open(workdir)
        self.host = _DaemonHost(workdir, console=False)
        self.mutator = Mutator(random.Random("seeds:control"), (b"{", b"}", b'"', b":", b","))
        self.inputs = 0

    def generate(self, rng: random.Random) -> bytes:
        self.mutator.rng = rng
        name = rng.choice(list(_CONTROL_SEEDS))
        if rng.random() < 0.05:
            name = rng.choice((*BOUNDARY_STRINGS[:8], "control/status", "calibrate/redo2"))
        seeds = _CONTROL_SEEDS.get(name, (None,))
        seed = rng.choice(seeds)
        pick = rng.random()
        if seed is None:
            payload = b"" if pick < 0.5 else self.mutator.random_bytes()
        elif pick < 0.5:
            payload = json_text(mutate_tree(rng, seed))
        elif pick < 0.9:
            payload = self.mutator.mutate(json_text(seed))
        else:
            payload = json_text(seed)
        return name.encode("utf-8", "surrogatepass") + b"\n" + payload

    def check(self, data: bytes) -> None:
        raw_name, _, payload = data.partition(b"\n")
        name = raw_name.decode("utf-8", "replace")
        host = self.host
        before = host.log.count
        service = host.daemon.control
        if service is None:
            raise Broken("the daemon has no control service")
        for profile in FUZZ_PROFILES:  # a deleted one comes back, so later requests can use it
            path = self.workdir / "profiles" / f"{profile}.json"
            if not path.exists():
                shutil.copy(self.workdir / "profiles" / f"{FUZZ_PROFILES[0]}.json", path)
        try:
            reply = host.run(asyncio.wait_for(service.handle(name, payload), REPLY_TIMEOUT_S))
        except ControlRefused as err:
            if not str(err) or "\n" in str(err):
                raise Broken(f"a refusal that is not one line: {str(err)[:300]!r}") from None
        except TimeoutError:
            raise Broken(f"no reply to {name!r} within {REPLY_TIMEOUT_S} s") from None
        else:
            if isinstance(reply, dict):
                json.dumps(reply, default=_no_default)
            elif not isinstance(reply, bytes):
                raise Broken(f"a reply that is neither an object nor bytes: {reply!r}")
        finally:
            if host.daemon.control is not None and host.daemon.control.calibration is not None:
                calibration = host.daemon.control.calibration
                if getattr(calibration, "session", None) is not None:
                    with contextlib.suppress(ControlRefused):
                        host.run(calibration.cancel({}))
        host.check_alive(before)
        self.inputs += 1
        if self.inputs % STREAM_CHECK_EVERY == 0:
            host.check_streaming()

    def close(self) -> None:
        try:
            self.host.check_streaming()
        finally:
            self.host.close()


def _no_default(value: Any) -> Any:
    raise Broken(f"a reply holds {type(value).__name__} {value!r}, which JSON cannot carry")


# --- console ---------------------------------------------------------------------------------

_PATHS = ("/", "/static/console.js", "/static/nope.js", "/api/status", "/api/calibration",
          "/api/profiles", "/api/control/gain", "/api/control/reload", "/api/control/profile",
          "/api/control/status", "/api/control/nope", "/api/stream", "/api/camera",
          "/api/prompt/flat", "/api/prompt/nope", "/api/animation/nope",
          "/api/animation/curl-radial%23again", "/api/../etc/passwd", "/%2e%2e/",
          "/api/")  # fmt: skip
_WS_SEEDS: tuple[Any, ...] = ({"rate_hz": 10}, {"rate_hz": 100}, {"rate_hz": 0.5}, {"rate_hz": 1e9})
#: The console's largest WebSocket message (bytes; a bigger one closes the socket, 1009).
_WS_LIMIT = 4096
_METHODS = ("GET", "POST", "PUT", "DELETE", "OPTIONS", "HEAD", "PATCH", "get", "G ET", "X" * 40)


class ConsoleTarget(Target):
    name = "console"
    doc = "HTTP requests to the web console's API on a real daemon: 4xx JSON refusals, no 5xx"
    share = 0.5

    def open(self, workdir: Path) -> None:
        super().open(workdir)
        self.host = _DaemonHost(workdir, console=True)
        self.inputs = 0
        port = self.host.console_port
        self.good_headers = [["Host", f"127.0.0.1:{port}"],
                             ["Authorization", f"Bearer {TOKEN}"]]  # fmt: skip
        self.origin = f"http://127.0.0.1:{port}"

    def generate(self, rng: random.Random) -> bytes:
        if rng.random() < 0.2:
            messages = [json_text(rng.choice(_WS_SEEDS)).decode("latin-1")
                        for _ in range(rng.randint(1, 3))]  # fmt: skip
            return json_text(mutate_tree(rng, {"ws": messages}) if rng.random() < 0.9 else
                             {"ws": messages})  # fmt: skip
        path = rng.choice(_PATHS)
        method = "POST" if path.startswith("/api/control/") else "GET"
        if rng.random() < 0.1:
            method = rng.choice(_METHODS)
        headers = [list(h) for h in self.good_headers]
        body = ""
        if method == "POST":
            headers.append(["Origin", self.origin])
            headers.append(["Content-Type", "application/json"])
            verb = path.rpartition("/")[2]
            seed = rng.choice(_CONTROL_SEEDS.get(verb, ({},)))
            body = json_text(seed if seed is not None else {}).decode("latin-1")
        request = {"method": method, "path": path, "headers": headers, "body": body}
        if rng.random() < 0.9:
            request = mutate_tree(rng, request)
        return json_text(request)

    def check(self, data: bytes) -> None:
        try:
            request = json.loads(data)
        except (ValueError, RecursionError):
            return  # not a request this target can send (the input format is ours, not HTTP)
        if not isinstance(request, dict):
            return
        host = self.host
        before = host.log.count
        if "ws" in request:
            messages = request["ws"] if isinstance(request["ws"], list) else [request["ws"]]
            texts = [m if isinstance(m, str) else json.dumps(m) for m in messages]
            try:
                host.run(asyncio.wait_for(self._websocket(texts), REPLY_TIMEOUT_S))
            except TimeoutError:
                raise Broken(f"no WebSocket reply within {REPLY_TIMEOUT_S} s to "
                             f"{texts!r:.200}") from None  # fmt: skip
            host.check_alive(before)
            return
        wire = _http_request(request)
        try:
            response = host.run(asyncio.wait_for(self._exchange(wire), REPLY_TIMEOUT_S))
        except TimeoutError:
            raise Broken(f"no response within {REPLY_TIMEOUT_S} s to {wire[:200]!r}") from None
        _judge_response(wire, response)
        host.check_alive(before)
        self.inputs += 1
        if self.inputs % STREAM_CHECK_EVERY == 0:
            host.check_streaming()

    async def _exchange(self, wire: bytes) -> bytes:
        reader, writer = await asyncio.open_connection("127.0.0.1", self.host.console_port)
        try:
            writer.write(wire)
            await writer.drain()
            return await reader.read()
        finally:
            writer.close()
            with contextlib.suppress(OSError):
                await writer.wait_closed()

    async def _websocket(self, messages: list[str]) -> None:
        import aiohttp

        port = self.host.console_port
        url = f"http://127.0.0.1:{port}/api/stream?token={TOKEN}"
        async with aiohttp.ClientSession() as client, client.ws_connect(
            url, headers={"Origin": self.origin}, max_msg_size=0
        ) as ws:  # fmt: skip
            for text in messages:
                await ws.send_str(text)
                while True:
                    msg = await ws.receive()
                    if msg.type is not aiohttp.WSMsgType.TEXT:
                        if len(text.encode()) > _WS_LIMIT and ws.close_code == 1009:
                            return  # too big for the console: refused by closing, as documented
                        raise Broken(f"the console closed the WebSocket ({ws.close_code}) on "
                                     f"{text!r:.200}")  # fmt: skip
                    reply = json.loads(msg.data)
                    if reply.get("type") in ("rate", "error"):
                        break  # stream frames and events may come first

    def close(self) -> None:
        try:
            self.host.check_streaming()
        finally:
            self.host.close()


def _field(value: Any) -> bytes:
    """A header name, value or request-line part: text, without CR, LF or NUL (the framing
    is ours: a request whose bytes cannot be framed is not what this target fuzzes)."""
    text = value if isinstance(value, str) else json.dumps(value)
    raw = text.encode("utf-8", "surrogatepass")
    return raw.replace(b"\r", b"").replace(b"\n", b"").replace(b"\x00", b"")


def _http_request(request: dict[str, Any]) -> bytes:
    """One HTTP/1.1 request with ``Content-Length`` and ``Connection: close``."""
    method = _field(request.get("method", "GET")).replace(b" ", b"") or b"GET"
    path = _field(request.get("path", "/")).replace(b" ", b"%20") or b"/"
    body = request.get("body", "")
    raw_body = body.encode("latin-1", "replace") if isinstance(body, str) else _field(body)
    lines = [method + b" " + path + b" HTTP/1.1"]
    headers = request.get("headers")
    for header in headers if isinstance(headers, list) else []:
        if isinstance(header, list) and len(header) == 2:
            name = _field(header[0]).replace(b":", b"").replace(b" ", b"")
            if name and name.lower() not in (b"content-length", b"connection",
                                             b"transfer-encoding", b"upgrade"):  # fmt: skip
                lines.append(name + b": " + _field(header[1]))
    lines.append(b"Content-Length: " + str(len(raw_body)).encode())
    lines.append(b"Connection: close")
    return b"\r\n".join(lines) + b"\r\n\r\n" + raw_body


def _judge_response(wire: bytes, response: bytes) -> None:
    head, _, body = response.partition(b"\r\n\r\n")
    status_line = head.split(b"\r\n", 1)[0]
    parts = status_line.split(b" ", 2)
    if len(parts) < 2 or not parts[0].startswith(b"HTTP/1.") or not parts[1].isdigit():
        raise Broken(f"no HTTP response (connection dropped) to {wire[:200]!r}: {response[:100]!r}")
    status = int(parts[1])
    if status >= 500:
        raise Broken(f"HTTP {status} to {wire[:200]!r}: {body[:200]!r}")
    headers = head.lower()
    if wire.startswith(b"HEAD "):
        return  # a HEAD reply has the headers of the GET one and no body
    path = wire.split(b" ", 2)[1] if wire.count(b" ") >= 2 else b""
    if 400 <= status < 500 and path.startswith(b"/api/") and b"application/json" in headers:
        try:
            error = json.loads(body)
        except ValueError:
            raise Broken(f"HTTP {status} with a body that is not JSON: {body[:200]!r}") from None
        if not isinstance(error, dict) or not isinstance(error.get("error"), str):
            raise Broken(f"HTTP {status} refusal without an error text: {body[:200]!r}")
    elif 400 <= status < 500 and path.startswith(b"/api/") and status != 400:
        raise Broken(f"HTTP {status} refusal that is not JSON: {head[:300]!r}")
