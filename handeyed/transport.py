"""The Zenoh side of the daemon: publishers, queryables, the liveliness token.

Only this module imports ``zenoh``. Zenoh calls its callbacks on its own threads; they do
nothing but hand the query over to the event loop with ``call_soon_threadsafe`` (never block,
never call Zenoh there). Publishing happens on the loop thread: ``put`` with
``CongestionControl.DROP`` waits at most ~1 ms before dropping, so it never stalls the loop.

Keys (DESIGN §4.2), under ``<namespace>/<glove>/``: ``joints`` and ``raw`` (publishers),
``status`` and ``calibration`` (queryables), ``control/<verb>`` (queryables), ``alive``
(liveliness token while frames flow).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
import logging
import time
from collections.abc import Awaitable, Callable
from typing import Any

import zenoh

from handeyed.config import ZenohConfig, is_loopback_endpoint
from handeyed.errors import ConfigError, TransportError

log = logging.getLogger(__name__)

JSON = zenoh.Encoding.APPLICATION_JSON

#: A query handler runs on the loop; it gets the query's parameters (str) and payload (bytes,
#: empty when none) and returns a JSON-able reply, or raises QueryRefused for an error reply.
QueryHandler = Callable[[str, bytes], Awaitable[Any] | Any]


class QueryRefused(Exception):
    """Raised by a query handler to send an error reply (``{"error": message}``)."""


def build_zenoh_config(cfg: ZenohConfig) -> zenoh.Config:
    """A ``zenoh.Config`` from ``[zenoh]``.

    Without ``config_file``: mode, listen and connect as given, multicast scouting off. With a
    native JSON5 file: the file is the base; ``mode``/``listen``/``connect`` override it only
    where they differ from handeyed's defaults, so a file's router list is kept.
    """
    defaults = ZenohConfig()
    if cfg.config_file:
        try:
            conf = zenoh.Config.from_file(cfg.config_file)
        except Exception as err:  # zenoh raises ZError with the parser's message
            raise ConfigError(f"not a valid Zenoh config: {err}", source=cfg.config_file) from err
        overrides = {
            "mode": (cfg.mode, defaults.mode),
            "listen/endpoints": (list(cfg.listen), list(defaults.listen)),
            "connect/endpoints": (list(cfg.connect), list(defaults.connect)),
        }
        for key, (value, default) in overrides.items():
            if value != default:
                conf.insert_json5(key, json.dumps(value))
        return conf
    conf = zenoh.Config()
    conf.insert_json5("mode", json.dumps(cfg.mode))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("listen/endpoints", json.dumps(list(cfg.listen)))
    conf.insert_json5("connect/endpoints", json.dumps(list(cfg.connect)))
    return conf


def client_config(endpoints: list[str] | tuple[str, ...]) -> zenoh.Config:
    """A client-mode config that connects to ``endpoints`` only (no scouting)."""
    conf = zenoh.Config()
    conf.insert_json5("mode", '"client"')
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("connect/endpoints", json.dumps(list(endpoints)))
    return conf


def open_client(
    endpoints: list[str] | tuple[str, ...], *, wait_s: float | None = None
) -> zenoh.Session:
    """A client session to ``endpoints``, retrying while nothing listens there yet.

    ``wait_s`` None waits forever; otherwise TransportError after that many seconds.
    """
    deadline = None if wait_s is None else time.monotonic() + wait_s
    warned = False
    while True:
        try:
            return zenoh.open(client_config(endpoints))
        except zenoh.ZError as err:
            if deadline is not None and time.monotonic() >= deadline:
                raise TransportError(
                    f"nothing answers on {', '.join(endpoints)} (is the daemon running?)"
                ) from err
            if not warned:
                log.warning("waiting for a Zenoh peer on %s …", ", ".join(endpoints))
                warned = True
            time.sleep(0.2)


def _secured(conf: zenoh.Config) -> bool:
    """True when the Zenoh config turns on access control or authentication."""
    try:
        if json.loads(conf.get_json("access_control/enabled")):
            return True
        usrpwd = json.loads(conf.get_json("transport/auth/usrpwd"))
        pubkey = json.loads(conf.get_json("transport/auth/pubkey"))
    except Exception:  # pragma: no cover - keys exist in every zenoh 1.x config
        return False
    return bool(usrpwd.get("user") or usrpwd.get("dictionary_file")) or any(pubkey.values())


def check_exposure(cfg: ZenohConfig, conf: zenoh.Config, control_enabled: bool) -> None:
    """Refuse control queryables on a non-loopback endpoint without access control or auth."""
    if not control_enabled or cfg.allow_remote_control or _secured(conf):
        return
    endpoints: list[str] = []
    for key in ("listen/endpoints", "connect/endpoints"):
        value = json.loads(conf.get_json(key))
        if isinstance(value, dict):  # per-mode form {"router": [...], "peer": [...]}
            value = value.get(cfg.mode, [])
        endpoints.extend(value or [])
    exposed = [ep for ep in endpoints if not is_loopback_endpoint(ep)]
    if exposed:
        raise ConfigError(
            f"control is enabled on non-loopback endpoint(s) {', '.join(exposed)} without Zenoh "
            "access control or authentication; configure them in zenoh.config_file, set "
            "zenoh.allow_remote_control = true, or set control.enabled = false",
            source=cfg.config_file or None,
            key="zenoh.listen",
        )


class ZenohTransport:
    """One Zenoh session with the daemon's declared entities.

    Create on the loop thread, ``open()``, then use ``publish_*`` and ``set_alive`` from the loop.
    ``close()`` undeclares everything and closes the session (safe to call twice).
    """

    def __init__(self, cfg: ZenohConfig, glove: str, *, control_enabled: bool = True) -> None:
        self.cfg = cfg
        self.glove = glove
        self.prefix = f"{cfg.namespace}/{glove}"
        self.control_enabled = control_enabled
        self._session: zenoh.Session | None = None
        self._pub_joints: zenoh.Publisher | None = None
        self._pub_raw: zenoh.Publisher | None = None
        self._token: zenoh.LivelinessToken | None = None
        self._queryables: list[Any] = []  # declared entities, kept alive with the session
        self._loop: asyncio.AbstractEventLoop | None = None
        self._tasks: set[asyncio.Task[None]] = set()
        self.published = 0
        self.query_errors = 0

    def key(self, suffix: str) -> str:
        return f"{self.prefix}/{suffix}"

    def open(self) -> None:
        self._loop = asyncio.get_running_loop()
        conf = build_zenoh_config(self.cfg)
        check_exposure(self.cfg, conf, self.control_enabled)
        try:
            self._session = zenoh.open(conf)
        except Exception as err:
            raise TransportError(f"cannot open the Zenoh session: {err}") from err
        self._pub_joints = self._declare_stream_publisher(self.key("joints"))
        self._pub_raw = self._declare_stream_publisher(self.key("raw"))
        log.info("zenoh %s session open, publishing under %s/", self.cfg.mode, self.prefix)

    def _declare_stream_publisher(self, key: str) -> zenoh.Publisher:
        """Latest wins: DROP under congestion (never stalls the loop), express, real-time."""
        return self.session.declare_publisher(
            key,
            encoding=JSON,
            congestion_control=zenoh.CongestionControl.DROP,
            priority=zenoh.Priority.REAL_TIME,
            express=True,
        )

    @property
    def session(self) -> zenoh.Session:
        if self._session is None:
            raise TransportError("the Zenoh session is not open")
        return self._session

    def publish_joints(self, payload: bytes) -> None:
        assert self._pub_joints is not None
        self._pub_joints.put(payload)
        self.published += 1

    def publish_raw(self, payload: bytes) -> None:
        assert self._pub_raw is not None
        self._pub_raw.put(payload)

    def set_alive(self, alive: bool) -> None:
        """Hold the ``alive`` liveliness token while frames flow; drop it otherwise."""
        if alive and self._token is None:
            self._token = self.session.liveliness().declare_token(self.key("alive"))
        elif not alive and self._token is not None:
            self._token.undeclare()
            self._token = None

    @property
    def alive(self) -> bool:
        return self._token is not None

    def declare_queryable(self, suffix: str, handler: QueryHandler) -> None:
        """Serve ``<prefix>/<suffix>``; ``handler`` runs on the loop, never on Zenoh's thread."""
        loop = self._loop
        assert loop is not None

        def on_query(query: zenoh.Query) -> None:  # Zenoh's thread: hand over, nothing else
            try:
                loop.call_soon_threadsafe(self._dispatch, query, handler)
            except RuntimeError:  # loop closed during shutdown
                query.drop()

        entity = self.session.declare_queryable(self.key(suffix), on_query, complete=True)
        self._queryables.append(entity)

    def _dispatch(self, query: zenoh.Query, handler: QueryHandler) -> None:
        task = asyncio.ensure_future(self._answer(query, handler))
        self._tasks.add(task)
        task.add_done_callback(self._tasks.discard)

    async def _answer(self, query: zenoh.Query, handler: QueryHandler) -> None:
        key = str(query.key_expr)
        try:
            payload = query.payload.to_bytes() if query.payload is not None else b""
            result = handler(str(query.parameters), payload)
            if asyncio.iscoroutine(result) or isinstance(result, asyncio.Future):
                result = await result
            body = result if isinstance(result, bytes) else json.dumps(result).encode()
            query.reply(key, body, encoding=JSON)
        except QueryRefused as err:
            self.query_errors += 1
            query.reply_err(json.dumps({"error": str(err)}).encode(), encoding=JSON)
        except Exception as err:  # a handler bug must not kill the daemon; say so to the caller
            self.query_errors += 1
            log.exception("query on %s failed", key)
            with contextlib.suppress(Exception):  # the session may be closing
                body = json.dumps({"error": f"internal error: {err}"}).encode()
                query.reply_err(body, encoding=JSON)
        finally:
            query.drop()

    async def close(self) -> None:
        if self._session is None:
            return
        for task in list(self._tasks):
            task.cancel()
        if self._tasks:
            await asyncio.gather(*self._tasks, return_exceptions=True)
        session, self._session = self._session, None
        self._token = None
        self._queryables.clear()
        # Closing undeclares every entity; it can take a moment, so keep it off the loop.
        await asyncio.to_thread(session.close)
