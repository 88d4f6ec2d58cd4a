"""Zenoh sessions: the only module of handeyed that imports ``zenoh``.

For the daemon, :class:`ZenohSession` is its one session: stream publishers, liveliness
tokens, and :meth:`ZenohSession.serve`, the adapter that answers the control service's
queryables. For everything else (the client commands, the bench, the tests) there are session
configs and small client helpers: :func:`open_client`, :func:`subscribe`, :func:`get`,
:func:`liveliness_keys`.

Zenoh calls its callbacks on its own threads; they do nothing but hand the query over to the
event loop with ``call_soon_threadsafe`` (never block, never call Zenoh there). Publishing
happens on the loop thread: ``put`` with ``CongestionControl.DROP`` waits at most ~1 ms before
dropping, so it never stalls the loop.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import time
from collections.abc import Awaitable, Callable, Iterable
from typing import Any, Protocol

import zenoh

from handeyed.config import ZenohConfig, is_loopback_endpoint
from handeyed.errors import ConfigError, ControlRefused, TransportError
from handeyed.transport import exposure, payloads
from handeyed.transport.keys import Keys

log = logging.getLogger(__name__)

JSON = zenoh.Encoding.APPLICATION_JSON
BINARY = zenoh.Encoding.APPLICATION_OCTET_STREAM
Session = zenoh.Session

#: A query handler is a coroutine on the loop; it gets the query's parameters (str) and payload
#: (bytes, empty when none) and returns a JSON-able reply (or raw bytes), or raises
#: ControlRefused.
QueryHandler = Callable[[str, bytes], Awaitable[Any]]


class Service(Protocol):
    """What :meth:`ZenohSession.serve` answers (see :class:`handeyed.control.ControlService`)."""

    @property
    def names(self) -> tuple[str, ...]: ...

    async def handle(self, name: str, payload: bytes) -> Any: ...


# --- configs ------------------------------------------------------------------------------------


def build_zenoh_config(cfg: ZenohConfig) -> zenoh.Config:
    """A ``zenoh.Config`` from ``[zenoh]``.

    Without ``config_file``: mode, listen and connect as given, multicast scouting off. With a
    native JSON5 file: the file is the base; ``mode``/``listen``/``connect`` override it only
    where they differ from handeyed's defaults, so a file's router list is kept.
    """
    defaults = ZenohConfig()
    if cfg.config_file:
        conf = _native_config(cfg.config_file)
        overrides = {
            "mode": (cfg.mode, defaults.mode),
            "listen/endpoints": (list(cfg.listen), list(defaults.listen)),
            "connect/endpoints": (list(cfg.connect), list(defaults.connect)),
        }
        for key, (value, default) in overrides.items():
            if value != default:
                conf.insert_json5(key, json.dumps(value))
        return _deep_stream_queue(conf)
    return session_config(cfg.mode, listen=cfg.listen, connect=cfg.connect)


def session_config(
    mode: str, *, listen: Iterable[str] = (), connect: Iterable[str] = ()
) -> zenoh.Config:
    """A config in ``mode`` (peer, client, router) on exactly these endpoints, no scouting."""
    return _on_endpoints(zenoh.Config(), mode, listen, connect)


def _native_config(path: str) -> zenoh.Config:
    """A native Zenoh JSON5 file (``[zenoh] config_file``); ConfigError naming it if bad."""
    try:
        return zenoh.Config.from_file(path)
    except Exception as err:  # zenoh raises ZError with the parser's message
        raise ConfigError(f"not a valid Zenoh config: {err}", source=path) from err


def _on_endpoints(conf: zenoh.Config, mode: str, listen: Iterable[str],
                  connect: Iterable[str]) -> zenoh.Config:  # fmt: skip
    """``conf`` in ``mode`` on exactly these endpoints, multicast scouting off."""
    conf.insert_json5("mode", json.dumps(mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", json.dumps(list(listen)))
    conf.insert_json5("connect/endpoints", json.dumps(list(connect)))
    return _deep_stream_queue(conf)


#: Batches the real-time transmit queue holds (Zenoh's default 2; its maximum 16).
REAL_TIME_QUEUE = 16
_QUEUE_KEY = "transport/link/tx/queue/size/real_time"


def _deep_stream_queue(conf: zenoh.Config) -> zenoh.Config:
    """The streams are published express at real-time priority with congestion control DROP:
    each record is a batch of its own, and Zenoh's default queue of 2 batches drops a put
    whenever its transmit thread is not scheduled within a millisecond (a busy machine),
    silently. :data:`REAL_TIME_QUEUE` batches ride out such a pause (a put still never waits);
    a native file that sets the size itself is left as it is."""
    if json.loads(conf.get_json(_QUEUE_KEY)) == 2:
        conf.insert_json5(_QUEUE_KEY, str(REAL_TIME_QUEUE))
    return conf


def client_config(endpoints: Iterable[str]) -> zenoh.Config:
    """A client-mode config that connects to ``endpoints`` only (no scouting)."""
    return session_config("client", connect=endpoints)


def daemon_endpoints(cfg: ZenohConfig) -> list[str]:
    """Where a client on this machine finds the daemon configured by ``[zenoh]`` (with its
    native ``config_file``, as the daemon's session reads it): the router or peers it connects
    to in client mode, else the endpoints it listens on (an any-address listener is reached on
    loopback)."""
    mode, listen, connect = cfg.mode, cfg.listen, cfg.connect
    if cfg.config_file:
        view = session_view(build_zenoh_config(cfg))
        mode, listen, connect = view.mode, view.listen, view.connect
    if mode == "client" or (connect and not listen):
        return list(connect)
    out = []
    for ep in listen:
        proto, _, rest = ep.partition("/")
        host, _, port = rest.rpartition(":")
        if host in ("0.0.0.0", "[::]", "::"):
            ep = f"{proto}/{'127.0.0.1' if host == '0.0.0.0' else '[::1]'}:{port}"
        out.append(ep)
    return out


def client_config_for(cfg: ZenohConfig, endpoints: Iterable[str]) -> zenoh.Config:
    """A client config to ``endpoints`` with the daemon's native Zenoh file (``config_file``:
    TLS, credentials) as its base when there is one."""
    base = _native_config(cfg.config_file) if cfg.config_file else zenoh.Config()
    return _on_endpoints(base, "client", (), endpoints)


def open_session(conf: zenoh.Config) -> zenoh.Session:
    """``zenoh.open``; TransportError with Zenoh's reason when it fails, or ConfigError naming
    ``zenoh.listen`` when a listen endpoint is taken (by another daemon: retrying cannot help,
    each instance needs its own port)."""
    try:
        return zenoh.open(conf)
    except zenoh.ZError as err:
        text = str(err)
        if "Address already in use" in text:
            endpoint = text.split("bound to ", 1)[-1].split(":", 2)
            where = ":".join(endpoint[:2]) if len(endpoint) >= 2 else "the endpoint"
            raise ConfigError(
                f"{where} is in use (another handeyed? each daemon needs its own listen port)",
                key="zenoh.listen",
            ) from err
        raise TransportError(f"cannot open the Zenoh session: {text}") from err


def open_client(
    endpoints: Iterable[str], *, wait_s: float | None = None, conf: zenoh.Config | None = None
) -> zenoh.Session:
    """A client session to ``endpoints`` (with ``conf``, e.g. :func:`client_config_for`),
    retrying while nothing listens there yet.

    ``wait_s`` None waits forever; otherwise TransportError after that many seconds.
    """
    endpoints = list(endpoints)
    deadline = None if wait_s is None else time.monotonic() + wait_s
    warned = False
    while True:
        try:
            return open_session(conf if conf is not None else client_config(endpoints))
        except TransportError as err:
            if deadline is not None and time.monotonic() >= deadline:
                raise TransportError(
                    f"nothing answers on {', '.join(endpoints)} (is the daemon running?)"
                ) from err
            if not warned:
                log.warning("waiting for a Zenoh peer on %s …", ", ".join(endpoints))
                warned = True
            time.sleep(0.2)


# --- client helpers -----------------------------------------------------------------------------


def stream_publisher(session: zenoh.Session, key: str, *, binary: bool = False) -> zenoh.Publisher:
    """A publisher for a stream: latest wins (DROP under congestion, never stalls the caller),
    express, real-time priority, JSON (``binary``: application/octet-stream). ``put(bytes)``
    publishes."""
    return session.declare_publisher(
        key,
        encoding=BINARY if binary else JSON,
        congestion_control=zenoh.CongestionControl.DROP,
        priority=zenoh.Priority.REAL_TIME,
        express=True,
    )


class StreamPublisher:
    """A :func:`stream_publisher` that knows whether anybody listens.

    ``matching`` is true while at least one subscriber anywhere in the Zenoh network matches
    the key (Zenoh's matching status, kept current by a matching listener on Zenoh's thread:
    a plain attribute write). A sink checks it before building a payload, so a stream nobody
    subscribes to costs the hot path one attribute read. A subscriber that has just been
    declared is matched within a round trip to its session; what was published before that
    could not have reached it either.
    """

    __slots__ = ("key", "matching", "_publisher", "_listener")

    def __init__(self, session: zenoh.Session, key: str, *, binary: bool = False) -> None:
        self.key = key
        self._publisher = stream_publisher(session, key, binary=binary)
        self._listener = self._publisher.declare_matching_listener(self._on_matching)
        # Read after the listener exists: a change after this read reaches the listener.
        self.matching: bool = bool(self._publisher.matching_status.matching)  # type: ignore[attr-defined]

    def _on_matching(self, status: zenoh.MatchingStatus) -> None:
        self.matching = bool(status.matching)

    def put(self, payload: bytes, *, attachment: bytes | None = None) -> None:
        if attachment is None:
            self._publisher.put(payload)
        else:
            self._publisher.put(payload, attachment=attachment)

    def undeclare(self) -> None:
        with contextlib.suppress(zenoh.ZError):
            self._listener.undeclare()
        with contextlib.suppress(zenoh.ZError):
            self._publisher.undeclare()


def subscribe(session: zenoh.Session, key: str, on_payload: Callable[[bytes], None]) -> Any:
    """Call ``on_payload(bytes)`` for every sample on ``key`` (on Zenoh's thread: keep it
    short, copy and hand over). Returns the subscriber; it lives as long as the session."""
    return session.declare_subscriber(key, lambda sample: on_payload(sample.payload.to_bytes()))


def subscribe_with_attachment(
    session: zenoh.Session, key: str, on_sample: Callable[[str, bytes, bytes | None], None]
) -> Any:
    """Call ``on_sample(key, payload, attachment)`` for every sample on ``key`` (``attachment``
    None when it has none). On Zenoh's thread, like :func:`subscribe`."""

    def callback(sample: zenoh.Sample) -> None:
        attachment = sample.attachment.to_bytes() if sample.attachment is not None else None
        on_sample(str(sample.key_expr), sample.payload.to_bytes(), attachment)

    return session.declare_subscriber(key, callback)


def get(
    session: zenoh.Session, key: str, payload: bytes | str | None = None, *, timeout: float = 5.0
) -> list[tuple[bool, bytes]]:
    """The replies to a query on ``key``: ``(ok, payload)`` each, in arrival order."""
    if isinstance(payload, str):
        payload = payload.encode()
    out = []
    for reply in session.get(key, payload=payload, timeout=timeout):
        if reply.ok is not None:
            out.append((True, reply.ok.payload.to_bytes()))
        elif reply.err is not None:
            out.append((False, reply.err.payload.to_bytes()))
    return out


def query_keys(session: zenoh.Session, pattern: str, *, timeout: float = 2.0) -> list[str]:
    """The keys that answer a query on ``pattern`` (e.g. every glove's ``status``)."""
    replies = session.get(pattern, timeout=timeout)
    return sorted({str(r.ok.key_expr) for r in replies if r.ok is not None})


def liveliness_keys(session: zenoh.Session, pattern: str, *, timeout: float = 2.0) -> list[str]:
    """The keys of the liveliness tokens alive now under ``pattern``."""
    replies = session.liveliness().get(pattern, timeout=timeout)
    return sorted(str(r.ok.key_expr) for r in replies if r.ok is not None)


def on_liveliness(
    session: zenoh.Session, pattern: str, on_change: Callable[[str, bool], None]
) -> Any:
    """Call ``on_change(key, alive)`` as tokens under ``pattern`` appear and go (history
    included). On Zenoh's thread."""

    def callback(sample: zenoh.Sample) -> None:
        on_change(str(sample.key_expr), sample.kind == zenoh.SampleKind.PUT)

    return session.liveliness().declare_subscriber(pattern, callback, history=True)


# --- exposure -----------------------------------------------------------------------------------


def session_view(conf: zenoh.Config) -> exposure.SessionView:
    """What of ``conf`` decides who reaches the session, read back from Zenoh itself (so the
    file is read exactly as Zenoh reads it, defaults included)."""

    def value(key: str) -> Any:
        return json.loads(conf.get_json(key))

    mode = value("mode") or "peer"
    endpoints: dict[str, tuple[str, ...]] = {}
    for key in ("listen/endpoints", "connect/endpoints"):
        found = value(key)
        if isinstance(found, dict):  # per-mode form {"router": [...], "peer": [...]}
            found = found.get(mode, [])
        endpoints[key] = tuple(found or ())
    return exposure.SessionView(
        mode=mode,
        listen=endpoints["listen/endpoints"],
        connect=endpoints["connect/endpoints"],
        multicast_scouting=value("scouting/multicast/enabled"),
        access_control=value("access_control") or {},
        usrpwd=value("transport/auth/usrpwd") or {},
        tls=value("transport/link/tls") or {},
    )


def key_exprs_intersect(a: str, b: str) -> bool:
    """True when key expressions ``a`` and ``b`` match a common key (Zenoh's own rule); a
    malformed one counts as intersecting, so a guard asking errs on the side of no."""
    try:
        return bool(zenoh.KeyExpr(a).intersects(zenoh.KeyExpr(b)))
    except Exception:  # zenoh raises ZError on a malformed key expression
        return True


def check_exposure(cfg: ZenohConfig, control_enabled: bool) -> None:
    """Refuse control queryables that someone unauthenticated could reach from another
    machine: through a non-loopback listener or multicast scouting unless the session's access
    control keeps them out, through a non-loopback router unless the daemon authenticates to
    it (:mod:`handeyed.transport.exposure` has the rules). ConfigError naming
    ``zenoh.config_file`` and what is missing; ``zenoh.allow_remote_control`` opts out."""
    if not control_enabled or cfg.allow_remote_control:
        return
    view = session_view(build_zenoh_config(cfg))
    listeners = [ep for ep in view.listen if not is_loopback_endpoint(ep)]
    if view.scouts:
        listeners.append("peers found by multicast scouting (scouting.multicast.enabled)")
    routers = [ep for ep in view.connect if not is_loopback_endpoint(ep)]
    if not listeners and not routers:
        return
    reached = ", ".join([*listeners, *routers])
    escape = "set zenoh.allow_remote_control = true, or set control.enabled = false"
    if not cfg.config_file:
        raise ConfigError(
            f"control is enabled on non-loopback endpoint(s) {reached} without Zenoh access "
            f"control or authentication; configure them in zenoh.config_file, {escape}",
            key="zenoh.listen" if listeners else "zenoh.connect",
        )
    control = Keys.pattern("control/**", cfg.namespace)
    problems = []
    if listeners:
        problems += exposure.listener_problems(view, control, key_exprs_intersect)
    if routers:
        problems += exposure.connect_problems(view, routers)
    if problems:
        raise ConfigError(
            f"{control} is reachable from {reached}, but {'; '.join(problems)} (README: "
            f'"A secure remote deployment"; or {escape})',
            source=cfg.config_file,
            key="zenoh.config_file",
        )


# --- the daemon's session -----------------------------------------------------------------------


#: Queries answered at once (each a task on the loop); one more is refused as busy, counted.
MAX_PENDING_QUERIES = 64


class ZenohSession:
    """The daemon's one Zenoh session, and what it declares on it.

    Create on the loop thread, :meth:`open`, then declare publishers and tokens and
    :meth:`serve` from the loop. :meth:`close` undeclares everything (safe to call twice).
    """

    def __init__(
        self,
        cfg: ZenohConfig,
        *,
        control_enabled: bool = True,
        max_pending_queries: int = MAX_PENDING_QUERIES,
    ) -> None:
        self.cfg = cfg
        self.control_enabled = control_enabled
        self.max_pending_queries = max_pending_queries
        #: Queries refused because :attr:`max_pending_queries` were being answered already.
        self.queries_refused = 0
        self._session: zenoh.Session | None = None
        self._entities: list[Any] = []  # declared queryables, kept alive with the session
        self._loop: asyncio.AbstractEventLoop | None = None
        self._tasks: set[asyncio.Task[None]] = set()
        #: Queries answered with an error (refused or failed).
        self.query_errors = 0

    def check(self) -> None:
        """Refuse an unsafe exposure (:func:`check_exposure`) before anything is opened."""
        check_exposure(self.cfg, self.control_enabled)

    def open(self) -> None:
        """Open the session (after :meth:`check`, which the composition root calls at once)."""
        self._loop = asyncio.get_running_loop()
        self._session = open_session(build_zenoh_config(self.cfg))
        log.info("zenoh %s session open", self.cfg.mode)

    @property
    def session(self) -> zenoh.Session:
        if self._session is None:
            raise TransportError("the Zenoh session is not open")
        return self._session

    def stream_publisher(self, key: str, *, binary: bool = False) -> StreamPublisher:
        """A stream's publisher that knows whether anybody listens (:class:`StreamPublisher`)."""
        return StreamPublisher(self.session, key, binary=binary)

    def subscriber(self, key: str, on_payload: Callable[[bytes], None]) -> Any:
        """Call ``on_payload(bytes)`` for every sample on ``key``, on Zenoh's thread (see
        :func:`subscribe`); ``undeclare()`` the result to stop."""
        return subscribe(self.session, key, on_payload)

    @property
    def zid(self) -> str:
        """This session's Zenoh id as Zenoh prints it (lowercase hex), e.g. for the entity names
        other Zenoh applications derive from it."""
        return str(self.session.info.zid())

    def token(self, key: str) -> zenoh.LivelinessToken:
        """Declare a liveliness token on ``key`` (``undeclare()`` drops it)."""
        return self.session.liveliness().declare_token(key)

    def serve(self, keys: Keys, service: Service) -> None:
        """Answer every name of ``service`` on its key (the Zenoh adapter of the control
        service): a JSON (or raw) reply, or ``{"error": reason}`` as an error reply."""
        for name in service.names:

            async def handler(params: str, payload: bytes, name: str = name) -> Any:
                return await service.handle(name, payload)

            self.declare_queryable(keys.query(name), handler)

    def declare_queryable(self, key: str, handler: QueryHandler) -> None:
        """Serve ``key``; ``handler`` runs on the loop, never on Zenoh's thread."""
        loop = self._loop
        assert loop is not None

        def on_query(query: zenoh.Query) -> None:  # Zenoh's thread: hand over, nothing else
            try:
                loop.call_soon_threadsafe(self._dispatch, query, handler)
            except RuntimeError:  # loop closed during shutdown
                query.drop()

        entity = self.session.declare_queryable(key, on_query, complete=True)
        self._entities.append(entity)

    def _dispatch(self, query: zenoh.Query, handler: QueryHandler) -> None:
        if len(self._tasks) >= self.max_pending_queries:
            self.queries_refused += 1
            if self.queries_refused == 1 or self.queries_refused % 1000 == 0:
                log.warning("%d queries being answered already: %d refused so far",
                            len(self._tasks), self.queries_refused)  # fmt: skip
            with contextlib.suppress(Exception):
                query.reply_err(payloads.encode(
                    {"error": f"busy: {len(self._tasks)} requests are being answered; try again"}
                ), encoding=JSON)  # fmt: skip
            query.drop()
            return
        task = asyncio.ensure_future(self._answer(query, handler))
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def _answer(self, query: zenoh.Query, handler: QueryHandler) -> None:
        key = str(query.key_expr)
        try:
            payload = query.payload.to_bytes() if query.payload is not None else b""
            result = await handler(str(query.parameters), payload)
            body = result if isinstance(result, bytes) else payloads.encode(result)
            query.reply(key, body, encoding=JSON)
        except ControlRefused as err:
            self.query_errors += 1
            query.reply_err(payloads.encode({"error": str(err)}), encoding=JSON)
        except Exception as err:  # a handler bug must not kill the daemon; say so to the caller
            self.query_errors += 1
            log.exception("query on %s failed", key)
            with contextlib.suppress(Exception):  # the session may be closing
                query.reply_err(payloads.encode({"error": f"internal error: {err}"}), encoding=JSON)
        finally:
            query.drop()

    def status(self) -> dict[str, Any]:
        """What the session's queryables did: answered with an error, refused as too many."""
        return {"pending_queries": len(self._tasks), "max_pending_queries":
                self.max_pending_queries, "query_errors": self.query_errors,
                "queries_refused": self.queries_refused}  # fmt: skip

    async def close(self) -> None:
        if self._session is None:
            return
        for task in list(self._tasks):
            task.cancel()
        if self._tasks:
            await asyncio.gather(*self._tasks, return_exceptions=True)
        session, self._session = self._session, None
        self._entities.clear()
        # Closing undeclares every entity; it can take a moment, so keep it off the loop.
        await asyncio.to_thread(session.close)
