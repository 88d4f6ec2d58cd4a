"""The glove driver: a supervisor that probes, configures, schedules and reconnects.

A :class:`GloveDriver` is a python-can style *source* over a :class:`~handeyed.glove.ports.Port`
(``start`` → ``records()`` → ``close``). It does not parse bytes, match replies or number
records: the codec (:class:`handeyed.protocol.host.HostCodec`) does all three. The driver only
decides what to send when, and what to do when the glove goes quiet or away::

    driver = GloveDriver("/dev/ttyUSB0", model="auto", rate_hz=100.0, mode="poll")
    await driver.start()              # open + probe + configure; DeviceInitError / DeviceTimeout
    print(driver.info)                # GloveInfo(model="cg2-22", n_sensors=22, hand="right", ...)
    async for record in driver.records():   # RawRecord, forever, across reconnects
        ...
    await driver.close()              # stops streaming (Ctrl-C), closes within 1 s

Modes. ``"poll"`` sends ``G`` on absolute deadlines (slot k at start + k × period: no drift;
missed slots are skipped and counted, never burst). ``"stream"`` sets the ``T`` period and sends
``S``, with the device timestamp on so lost records are seen exactly. ``"stream16"`` (CG III) sets
the level-one stream rate and sends ``1S`` (61-byte 12-bit records).

``seq`` (the codec's) is continuous across reconnects: a gap means a record was lost (a poll left
unanswered, a stream record dropped, the slots of time spent disconnected). A poll slot the host
skipped because it was late is *not* a gap: the glove never made that record; such slots are
counted in ``stats.missed_slots``.

Faults. Bad bytes are resynchronised by the codec and counted (``stats.resyncs``). A glove that
stops answering moves the link to ``STALLED`` after ``reply_timeout_s``; the driver keeps trying.
A port that disappears moves it to ``DISCONNECTED``; the driver reopens it on its one
:class:`Backoff` policy and resumes. A glove unplugged from its box (records carrying ``e g``)
is reported as ``STALLED`` and ``stats.glove_connected`` is false; such records carry no sensor
data and are not delivered. ``on_state(LinkState)`` is called on the loop on every change.

Time is the event loop's (deadlines, timeouts, backoff) and ``clock``'s wall time (``t_ns``),
so on a :class:`~handeyed.clock.VirtualTimeLoop` with the ``virtual`` port every behaviour
above is exact and repeatable.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
from collections import deque
from collections.abc import AsyncIterator, Callable, Iterator
from dataclasses import dataclass
from typing import Any

from handeyed.clock import SYSTEM_CLOCK, Clock
from handeyed.errors import (
    DeviceError,
    DeviceInitError,
    DeviceIOError,
    DeviceReportedError,
    DeviceTimeout,
    DeviceUnsupported,
)
from handeyed.glove.loop_device import loop_clock
from handeyed.glove.poll_schedule import PollSchedule
from handeyed.glove.ports import Link, Port
from handeyed.glove.serial_port import SerialPort
from handeyed.gloves import (
    AUTO,
    BAUD,
    CG3_BASE_FPS,
    GLOVE_MODELS,
    MODES,
    achievable_rate_hz,
    detect_model,
)
from handeyed.protocol import commands as c
from handeyed.protocol.events import NEED_DATA, ErrorReply, FrameDropped, Reply
from handeyed.protocol.host import HostCodec
from handeyed.records import LinkState, RawRecord

log = logging.getLogger(__name__)

#: Records buffered for a slow consumer before the oldest is dropped (10 s at 100 Hz).
QUEUE_LIMIT = 1000
#: How long the Ctrl-C that stops a glove left streaming may take to be echoed, s.
STOP_SETTLE_S = 0.3


@dataclass(frozen=True, slots=True)
class Backoff:
    """The one reconnect policy: wait ``first_s``, then ``factor`` times longer, at most
    ``max_s`` (DESIGN §8: a returning glove streams again within a second)."""

    first_s: float = 0.05
    factor: float = 2.0
    max_s: float = 1.0

    def delays(self) -> Iterator[float]:
        """The waits before each retry, seconds."""
        delay = self.first_s
        while True:
            yield delay
            delay = min(delay * self.factor, self.max_s)


@dataclass(frozen=True, slots=True)
class GloveInfo:
    """Who the glove says it is (from ``?G ?S ?R ?i ?V``).

    ``model`` is a :data:`handeyed.gloves.GLOVE_MODELS` name, ``sensors`` the sensor names in
    record order, ``status`` the raw ``?G`` byte (3 = initialised and glove connected),
    ``version`` the ``?V`` firmware version ``"major.minor"``, ``text`` the ``?i`` text.
    """

    model: str
    n_sensors: int
    sensors: tuple[str, ...]
    hand: str
    version: str
    status: int
    text: str
    port: str

    @property
    def connected(self) -> bool:
        return self.status & 0x03 == 0x03

    def as_json(self) -> dict[str, Any]:
        return {
            "model": self.model,
            "sensors": self.n_sensors,
            "sensor_names": list(self.sensors),
            "hand": self.hand,
            "version": self.version,
            "status": self.status,
            "connected": self.connected,
            "text": self.text,
            "port": self.port,
        }


@dataclass(frozen=True, slots=True)
class LinkStats:
    """A snapshot of the link's counters.

    ``frames`` records delivered; ``dropped`` records known lost (the codec's seq gaps);
    ``missed_slots`` poll slots skipped because the previous poll was still outstanding;
    ``resyncs`` and ``dropped_bytes`` the codec's; ``reconnects`` successful reopens;
    ``timeouts`` polls or replies that got no answer in time; ``overflow`` records dropped because
    the consumer was too slow; ``unplugged_records`` records that said ``e g``;
    ``too_fast_records`` records that said ``e s``.
    """

    state: LinkState
    frames: int
    dropped: int
    missed_slots: int
    resyncs: int
    dropped_bytes: int
    reconnects: int
    timeouts: int
    overflow: int
    unplugged_records: int
    too_fast_records: int
    glove_connected: bool


def period_words(rate_hz: float) -> tuple[int, int]:
    """``T`` words (w1, w2) for ``rate_hz``: period w1 × w2 / 115200 s, w1 ≤ 65535."""
    ticks = BAUD / rate_hz
    w2 = max(1, math.ceil(ticks / 65535))
    return max(1, round(ticks / w2)), w2


def stream16_settings(rate_hz: float) -> tuple[int, int]:
    """(multiplier 1..4, USB divider 1..9) whose 30 × k / d is closest to ``rate_hz``."""
    return min(
        ((k, d) for k in range(1, 5) for d in range(1, 10)),
        key=lambda kd: (abs(CG3_BASE_FPS * kd[0] / kd[1] - rate_hz), kd[1]),
    )


def retryable(err: DeviceError) -> bool:
    """Whether trying again can help: a port that is not there yet or a glove that is silent,
    yes; a glove that is not what the configuration says (:class:`DeviceUnsupported`), no."""
    return not isinstance(err, DeviceUnsupported)


class _Waiter:
    """The one request in flight: the command and the future its reply resolves."""

    __slots__ = ("command", "future")

    def __init__(self, command: c.Command, future: asyncio.Future[Reply]) -> None:
        self.command = command
        self.future = future


class GloveDriver:
    """A CyberGlove on a :class:`~handeyed.glove.ports.Port`. See the module docstring.

    ``port`` is a Port, or a device path (a ``serial`` port at ``baud``); ``model`` ``"auto"`` or
    a :data:`~handeyed.gloves.GLOVE_MODELS` name; ``rate_hz`` records per second; ``mode`` one of
    :data:`~handeyed.gloves.MODES`; ``reply_timeout_s`` how long the glove may stay silent before
    the link is ``STALLED``; ``digital_filter`` ``None`` keeps the glove's filter on when
    ``rate_hz`` is achievable with it and turns it off otherwise; ``status_byte`` /
    ``timestamps`` put the status byte / device timestamp in 8-bit records (stream mode always
    turns timestamps on); ``clock`` stamps records (``t_ns``; default: the loop's own clock
    at :meth:`start`, a virtual-time loop's virtual one, else the system's); ``backoff`` paces
    reconnects.
    """

    def __init__(
        self,
        port: Port | str,
        model: str = AUTO,
        rate_hz: float = 100.0,
        mode: str = "poll",
        *,
        on_state: Callable[[LinkState], None] | None = None,
        reply_timeout_s: float = 0.5,
        baud: int = BAUD,
        digital_filter: bool | None = None,
        status_byte: bool = False,
        timestamps: bool = False,
        clock: Clock | None = None,
        backoff: Backoff = Backoff(),
    ) -> None:
        self.port = port if isinstance(port, Port) else SerialPort(port, baud)
        name = self.port.name
        if model != AUTO and model not in GLOVE_MODELS:
            raise DeviceInitError(
                f"{name}: unknown glove model {model!r} (known: {AUTO}, {', '.join(GLOVE_MODELS)})"
            )
        if mode not in MODES:
            raise DeviceInitError(f"{name}: unknown mode {mode!r} (known: {', '.join(MODES)})")
        if not rate_hz > 0:
            raise DeviceInitError(f"{name}: rate_hz must be positive, got {rate_hz}")
        self.model = model
        self.rate_hz = float(rate_hz)
        self.mode = mode
        self.reply_timeout_s = float(reply_timeout_s)
        self.digital_filter = digital_filter
        self.status_byte = status_byte
        self.timestamps = timestamps or mode == "stream"
        self.clock = clock or SYSTEM_CLOCK
        self._loop_clock = clock is None  # the loop's own, found at start()
        self.backoff = backoff
        self.on_state = on_state
        self._state = LinkState.CLOSED
        self._info: GloveInfo | None = None
        self._codec = HostCodec()
        self._link: Link | None = None
        self._request_waiter: _Waiter | None = None
        self._schedule: PollSchedule | None = None  # poll mode, made on the first link
        self._queue: deque[RawRecord] = deque()
        self._consumer: Callable[[RawRecord], None] | None = None
        self._delivered: asyncio.Future[None] | None = None  # ends deliver()
        self._queue_event = asyncio.Event()
        self._task: asyncio.Task[None] | None = None
        self._closing = False
        self._glove_connected = True
        self._multiplier, self._divider = 1, 1
        self._conn: object | None = None  # identity of the open connection
        self._last_record_s = 0.0  # loop time of the last record
        # Counters the codec does not keep.
        self._frames = 0
        self._reconnects = 0
        self._timeouts = 0
        self._overflow = 0
        self._unplugged_records = 0
        self._too_fast_records = 0

    # -- public surface --------------------------------------------------------------------------

    @property
    def name(self) -> str:
        """The port's name, for messages."""
        return self.port.name

    @property
    def info(self) -> GloveInfo:
        """The probed :class:`GloveInfo` (after :meth:`start`)."""
        if self._info is None:
            raise DeviceInitError(f"{self.name}: driver not started")
        return self._info

    @property
    def state(self) -> LinkState:
        return self._state

    @property
    def period_s(self) -> float:
        """The record period the driver asked for, s."""
        if self.mode == "stream16":
            return self._divider / (CG3_BASE_FPS * self._multiplier)
        return 1.0 / self.rate_hz

    @property
    def poll_lateness_s(self) -> tuple[float, ...]:
        """How late each recent ``G`` left after its absolute deadline, s (poll mode only).

        The loop's period jitter: 0 means the poll went out exactly on its slot; negative values
        (at most :data:`~handeyed.glove.poll_schedule.TIMER_LEAD_S`) are polls sent just before it.
        """
        return () if self._schedule is None else tuple(self._schedule.lateness_s)

    @property
    def stats(self) -> LinkStats:
        codec = self._codec
        return LinkStats(
            state=self._state,
            frames=self._frames,
            dropped=codec.lost_records,
            missed_slots=0 if self._schedule is None else self._schedule.missed_slots,
            resyncs=codec.resyncs,
            dropped_bytes=codec.dropped_bytes,
            reconnects=self._reconnects,
            timeouts=self._timeouts,
            overflow=self._overflow,
            unplugged_records=self._unplugged_records,
            too_fast_records=self._too_fast_records,
            glove_connected=self._glove_connected,
        )

    async def start(
        self, *, retry: bool = False, on_retry: Callable[[DeviceError, float], None] | None = None
    ) -> None:
        """Open the port, probe and configure the glove, and start delivering records.

        Raises :class:`DeviceInitError` (port cannot be opened, wrong glove) or
        :class:`DeviceTimeout` (the glove does not answer); the port is closed again then (also
        when the call is cancelled). With ``retry`` a missing port or a silent glove is waited
        for on the :class:`Backoff` policy (until :meth:`close`), ``on_retry(error, delay_s)``
        told of each wait; :class:`DeviceUnsupported` is raised at once either way.
        """
        if self._task is not None:
            return
        if self._loop_clock:
            self.clock = loop_clock(asyncio.get_running_loop())
        self._closing = False
        delays = self.backoff.delays()
        while True:
            try:
                await self._connect()
                break
            except DeviceError as err:
                await self._drop_link()
                self._set_state(LinkState.CLOSED)
                if not retry or not retryable(err) or self._closing:
                    raise
                delay = next(delays)
                log.warning("glove on %s not answering (%s); retrying in %.2f s",
                            self.name, err, delay)  # fmt: skip
                if on_retry is not None:
                    on_retry(err, delay)
                await asyncio.sleep(delay)
                if self._closing:
                    raise
            except BaseException:  # cancelled (or a bug): leave nothing open
                await self._drop_link()
                self._set_state(LinkState.CLOSED)
                raise
        self._task = asyncio.get_running_loop().create_task(self._supervise(), name="glove-link")

    async def records(self) -> AsyncIterator[RawRecord]:
        """Records as they arrive, across reconnects, until :meth:`close`.

        If the supervisor itself failed (a bug: it handles every glove fault), its exception is
        raised here rather than the stream going silent.
        """
        while True:
            while self._queue:
                yield self._queue.popleft()
            task = self._task
            if self._closing or task is None:
                return
            if task.done():
                err = None if task.cancelled() else task.exception()
                if err is not None:
                    raise err
                return
            self._queue_event.clear()
            await self._queue_event.wait()

    async def deliver(self, consumer: Callable[[RawRecord], None]) -> None:
        """Hand every record to ``consumer(record)`` as it arrives, until :meth:`close`.

        The push form of :meth:`records` for a consumer that does its work at once (the
        daemon's pipeline and sinks): ``consumer`` is called on the loop, inside the port's
        read callback, so a record costs no queue, no task switch and no future. Records that
        arrived before the call are handed over first. If ``consumer`` raises, delivery stops
        and the exception is raised here; so is the supervisor's, if it failed (a bug).
        """
        if self._consumer is not None:
            raise RuntimeError(f"{self.name}: records are already being delivered")
        done: asyncio.Future[None] = asyncio.get_running_loop().create_future()
        while self._queue:
            consumer(self._queue.popleft())
        task = self._task
        if self._closing or task is None:
            return
        self._consumer, self._delivered = consumer, done
        task.add_done_callback(self._end_delivery)
        try:
            await done
        finally:
            task.remove_done_callback(self._end_delivery)
            self._consumer = self._delivered = None

    def _end_delivery(
        self, task: asyncio.Task[None] | None = None, err: Exception | None = None
    ) -> None:
        done = self._delivered
        if done is None or done.done():
            return
        if err is None and task is not None and not task.cancelled():
            err = task.exception()  # type: ignore[assignment]
        if err is not None:
            done.set_exception(err)
        else:
            done.set_result(None)

    async def close(self) -> None:
        """Stop streaming (Ctrl-C), close the port; returns within about a second."""
        self._closing = True
        self._queue_event.set()
        self._end_delivery()
        task, self._task = self._task, None
        if task is not None:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await asyncio.wait_for(task, 0.4)
        link = self._link
        if link is not None and self.mode != "poll":
            with contextlib.suppress(Exception):
                link.write(c.encode(c.Stop()))
        await self._drop_link()
        self.port.close()  # what the port holds between connections (a replayed glove's timers)
        self._set_state(LinkState.CLOSED)

    # -- connection ------------------------------------------------------------------------------

    async def _open(self) -> Link:
        self._set_state(LinkState.CONNECTING)
        conn = self._conn = object()
        link = await self.port.open(lambda data, t_ns: self._on_bytes(conn, data, t_ns), self.clock)
        self._link = link
        # A new connection: the codec forgets what it was waiting for and what it learnt, keeps
        # seq; bytes before the first reply are an earlier session's (a glove left streaming).
        self._codec.reset(stale_input=True)
        return link

    async def _connect(self) -> None:
        """Open, probe, configure, begin delivery (one connection)."""
        await self._open()
        self._set_state(LinkState.PROBING)
        await self._handshake()
        self._set_state(LinkState.STREAMING)

    async def _identify(self) -> GloveInfo:
        """Who is on the line: stop a stream left running (it would drown the probe), probe.
        DeviceUnsupported when it is not the glove this driver first found: everything
        downstream (profile, keys, record length) is made for that one."""
        await self._settle_stop()
        info = await self._probe()
        known = self._info
        if known is not None and (info.model, info.hand) != (known.model, known.hand):
            raise DeviceUnsupported(
                f"{self.name}: a different glove came back ({info.model}, {info.hand} hand; "
                f"was {known.model}, {known.hand}): restart handeyed to use it",
                key="glove.port",
            )
        self._info = info
        return info

    async def _handshake(self) -> None:
        """Identify the glove and configure it to stream or answer polls: on a new connection,
        and to restart a stalled stream on the same one."""
        await self._configure(await self._identify())
        self._last_record_s = asyncio.get_running_loop().time()

    async def _drop_link(self) -> None:
        link, self._link, self._conn = self._link, None, None
        self._fail_pending(DeviceIOError(f"{self.name}: port closed"))
        if link is not None:
            link.close()
            with contextlib.suppress(asyncio.TimeoutError, asyncio.CancelledError):
                await asyncio.wait_for(asyncio.shield(link.lost), 0.4)

    async def _settle_stop(self) -> None:
        """Send Ctrl-C and wait for its echo; whatever came before it was stale."""
        with contextlib.suppress(DeviceTimeout):
            await self._request(c.Stop(), timeout=min(self.reply_timeout_s, STOP_SETTLE_S))
        # The tail of a stream cut short by the stop is not the glove's fault either.
        self._codec.reset(stale_input=True)

    async def _probe(self) -> GloveInfo:
        status = (await self._request(c.Query("G"))).payload[0]
        n_sensors = (await self._request(c.Query("S"))).payload[0]
        right = (await self._request(c.Query("R"))).payload[0]
        text = (await self._request(c.Query("i"))).payload.decode("latin-1").strip()
        v = (await self._request(c.Query("V"))).payload
        model = self._decide_model(n_sensors, text)
        gm = GLOVE_MODELS[model]
        return GloveInfo(
            model=model,
            n_sensors=n_sensors,
            sensors=gm.sensors,
            hand="right" if right else "left",
            version=f"{v[0]}.{v[1]}" if len(v) >= 2 else "",
            status=status,
            text=text,
            port=self.name,
        )

    def _decide_model(self, n_sensors: int, text: str) -> str:
        detected = detect_model(n_sensors, text)
        if detected is None:
            raise DeviceUnsupported(
                f"{self.name}: glove reports {n_sensors} sensors (expected 18 or 22)",
                key="glove.port",
            )
        if self.model == AUTO:
            return detected
        expected = GLOVE_MODELS[self.model].n_sensors
        if expected != n_sensors:
            raise DeviceUnsupported(
                f"{self.name}: glove.model: configured model {self.model} has {expected} "
                f"sensors, the glove reports {n_sensors}",
                key="glove.model",
            )
        return self.model

    async def _configure(self, info: GloveInfo) -> None:
        gm = GLOVE_MODELS[info.model]
        if self.mode not in gm.modes:
            raise DeviceUnsupported(
                f"{self.name}: glove.mode: mode {self.mode} needs a CyberGlove III, "
                f"found {info.model}",
                key="glove.mode",
            )
        if self.mode == "stream16":
            self._multiplier, self._divider = stream16_settings(self.rate_hz)
            self._codec.period_ns = round(self.period_s * 1e9)
            await self._request(c.StreamSettings(f"{self._multiplier}0101{self._divider}1"))
            self._send(c.StartStream16())
            return
        n = gm.n_sensors
        length = n + 2 + (5 if self.timestamps else 0) + (1 if self.status_byte else 0)
        filtered = self.digital_filter
        if filtered is None:
            filtered = achievable_rate_hz(n, filtered=True, record_bytes=length) >= self.rate_hz
        await self._request(c.SetFlag("F", filtered))
        await self._request(c.SetFlag("U", self.status_byte))
        await self._request(c.SetFlag("D", self.timestamps))
        top = achievable_rate_hz(n, filtered=filtered, record_bytes=length)
        if self.rate_hz > top:
            log.warning(
                "%s: %.1f records/s is more than the glove can send (%.1f); expect missed slots",
                self.name, self.rate_hz, top,
            )  # fmt: skip
        self._codec.period_ns = round(1e9 / self.rate_hz)
        if self.mode == "stream":
            # Clamped to what the glove can keep, a hair below so rounding never makes the
            # period too short (the glove would flag every record "e s").
            w1, w2 = period_words(min(self.rate_hz, top * 0.999))
            self._codec.period_ns = round(w1 * w2 * 1e9 / BAUD)
            await self._request(c.SetPeriod(w1, w2))
            self._send(c.StartStream())

    # -- requests --------------------------------------------------------------------------------

    def _send(self, cmd: c.Command) -> None:
        link = self._link
        if link is None:
            raise DeviceIOError(f"{self.name}: port is not open")
        link.write(self._codec.send(cmd))

    async def _request(self, cmd: c.Command, timeout: float | None = None) -> Reply:
        """Send ``cmd`` and wait for its reply (``DeviceTimeout`` after ``timeout``)."""
        wait_s = self.reply_timeout_s if timeout is None else timeout
        waiter = _Waiter(cmd, asyncio.get_running_loop().create_future())
        self._request_waiter = waiter
        try:
            self._send(cmd)
            return await asyncio.wait_for(waiter.future, wait_s)
        except TimeoutError:
            self._timeouts += 1
            self._abandon(cmd)
            raise DeviceTimeout(
                f"{self.name}: no reply to {type(cmd).__name__} within {wait_s:.2f} s"
            ) from None
        finally:
            if self._request_waiter is waiter:
                self._request_waiter = None

    def _abandon(self, cmd: c.Command) -> None:
        """Stop the codec waiting for ``cmd``'s reply, so later replies line up again."""
        codec = self._codec
        if codec.pending and codec.pending[0] == cmd:
            codec.abandon_oldest()

    def _fail_pending(self, err: Exception) -> None:
        waiter, self._request_waiter = self._request_waiter, None
        if waiter is not None and not waiter.future.done():
            waiter.future.set_exception(err)

    # -- bytes in --------------------------------------------------------------------------------

    def _on_bytes(self, conn: object, data: bytes, t_ns: int) -> None:
        if conn is not self._conn:
            return  # a late chunk from a connection already dropped
        codec = self._codec
        codec.receive_data(data, t_ns)
        while True:
            event = codec.next_event()
            if event is NEED_DATA:
                return
            if isinstance(event, RawRecord):
                self._on_record(event)
            elif isinstance(event, Reply | ErrorReply):
                self._on_reply(event)
            elif isinstance(event, FrameDropped):
                log.debug("%s: %s", self.name, event)
                if isinstance(event.command, c.Poll) and self._schedule is not None:
                    self._schedule.answered()  # damaged: poll again at the next slot

    def _on_reply(self, event: Reply | ErrorReply) -> None:
        waiter = self._request_waiter
        if waiter is None or waiter.command != event.command or waiter.future.done():
            return  # a reply nobody waits for any more (its request timed out)
        if isinstance(event, Reply):
            waiter.future.set_result(event)
        else:
            waiter.future.set_exception(DeviceReportedError(event.code, f"{self.name}: {event}"))

    def _on_record(self, record: RawRecord) -> None:
        self._last_record_s = asyncio.get_running_loop().time()
        if self._schedule is not None:
            self._schedule.answered()
        if "s" in record.errors:
            self._too_fast_records += 1
        if "g" in record.errors:
            self._unplugged_records += 1
            if self._glove_connected:
                log.warning("%s: the glove is unplugged from its box", self.name)
            self._glove_connected = False
            self._set_state(LinkState.STALLED)
            return
        if not self._glove_connected:
            log.info("%s: the glove is plugged in again", self.name)
            self._glove_connected = True
        self._set_state(LinkState.STREAMING)
        self._frames += 1
        consumer = self._consumer
        if consumer is not None:
            try:
                consumer(record)
            except Exception as err:  # the consumer's bug: deliver() raises it
                self._consumer = None
                self._end_delivery(err=err)
            return
        if len(self._queue) >= QUEUE_LIMIT:
            self._queue.popleft()
            self._overflow += 1
        self._queue.append(record)
        self._queue_event.set()

    def _set_state(self, state: LinkState) -> None:
        if state is self._state:
            return
        self._state = state
        log.debug("%s: link %s", self.name, state.value)
        if self.on_state is not None:
            try:
                self.on_state(state)
            except Exception:  # a bad callback must not break the link
                log.exception("on_state callback failed")

    # -- the supervisor --------------------------------------------------------------------------

    async def _supervise(self) -> None:
        """Deliver; on a lost port reopen with backoff; on silence mark STALLED and retry."""
        while not self._closing:
            link = self._link
            try:
                if link is None:
                    await self._reconnect()
                    continue
                if self.mode == "poll":
                    await self._poll_until_lost(link)
                else:
                    await self._watch_stream(link)
            except DeviceIOError as err:
                log.debug("%s: %s", self.name, err)
            except DeviceError as err:  # the glove answered wrongly: start the link over
                log.warning("%s: %s; reconnecting", self.name, err)
            if self._closing:
                return
            log.warning("%s: port lost; reconnecting", self.name)
            self._set_state(LinkState.DISCONNECTED)
            await self._drop_link()

    async def _reconnect(self) -> None:
        delays = self.backoff.delays()
        while not self._closing:
            try:
                await self._connect()
            except DeviceError as err:
                level = logging.WARNING if isinstance(err, DeviceUnsupported) else logging.DEBUG
                log.log(level, "%s: reconnect failed: %s", self.name, err)
                await self._drop_link()
                self._set_state(LinkState.DISCONNECTED)
                await asyncio.sleep(next(delays))
                continue
            self._reconnects += 1
            log.info("%s: reconnected", self.name)
            return

    async def _poll_until_lost(self, link: Link) -> None:
        """Poll on absolute deadlines (:class:`PollSchedule`, timer callbacks on the loop)
        until the port is lost (returns) or close."""
        loop = asyncio.get_running_loop()
        failed: asyncio.Future[None] = loop.create_future()

        def send() -> bool:
            try:
                self._send(c.Poll())
            except DeviceIOError:
                if not failed.done():
                    failed.set_result(None)
                return False
            return True

        def silence() -> None:
            # Silence for reply_timeout_s gives the poll up; the glove may be back by the next.
            if link.lost.done():
                return
            self._abandon(c.Poll())
            self._timeouts += 1
            self._set_state(LinkState.STALLED)

        schedule = self._schedule
        if schedule is None:
            schedule = self._schedule = PollSchedule(loop, 1.0 / self.rate_hz, self.reply_timeout_s)
        schedule.resume(send, silence)
        try:
            await asyncio.wait([link.lost, failed], return_when=asyncio.FIRST_COMPLETED)
        finally:
            schedule.stop()
        raise DeviceIOError(f"{self.name}: port closed")

    async def _watch_stream(self, link: Link) -> None:
        """Watch a stream; after ``reply_timeout_s`` of silence, STALLED, then restart it."""
        loop = asyncio.get_running_loop()
        while not link.lost.done():
            await asyncio.wait([link.lost], timeout=self.reply_timeout_s / 2)
            if link.lost.done():
                break
            if loop.time() - self._last_record_s < self.reply_timeout_s:
                continue
            self._set_state(LinkState.STALLED)
            self._timeouts += 1
            try:
                await self._handshake()
            except DeviceTimeout:
                continue  # still silent: try again after another timeout
            except DeviceError as err:  # it answered, but wrongly: reopen and probe afresh
                log.warning("%s: restarting the stream failed: %s", self.name, err)
                break
        raise DeviceIOError(f"{self.name}: port closed")


async def probe(
    port: Port | str, timeout_s: float = 1.0, *, clock: Clock = SYSTEM_CLOCK
) -> GloveInfo:
    """Open ``port``, ask the glove who it is, close.

    Raises :class:`DeviceInitError` (no such port, not a glove) or :class:`DeviceTimeout`.
    """
    driver = GloveDriver(port, reply_timeout_s=timeout_s, clock=clock)
    try:
        await driver._open()
        return await driver._identify()
    finally:
        await driver._drop_link()
