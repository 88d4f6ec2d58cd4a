"""The asyncio glove driver: open the port, probe, configure, deliver records, survive faults.

A :class:`GloveDriver` is a python-can style *source*: a small surface
(``start`` → ``records()`` → ``close``), with the protocol itself in the pure codec
(:class:`handeyed.protocol.host.HostCodec`) and this module only moving bytes and time::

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

``seq`` is the link's own record index, continuous across reconnects: a gap means a record was
lost (a poll left unanswered, a stream record dropped, the slots of time spent disconnected).
A poll slot the host itself skipped because it was late is *not* a gap: the glove never made
that record; such slots are counted in ``stats.missed_slots``.

Faults. Bad bytes are resynchronised by the codec and counted (``stats.resyncs``). A glove that
stops answering moves the link to ``STALLED`` after ``reply_timeout_s``; the driver keeps trying.
A port that disappears moves it to ``DISCONNECTED``; the driver reopens with exponential backoff
(50 ms doubling to 1 s) and resumes. A glove unplugged from its box (records carrying ``e g``)
is reported as ``STALLED`` and ``stats.glove_connected`` is false; such records carry no sensor
data and are not delivered. ``on_state(LinkState)`` is called on the loop on every change.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import math
import time
from collections import deque
from collections.abc import AsyncIterator, Callable
from dataclasses import dataclass, replace
from typing import Any

from handeyed.errors import DeviceError, DeviceInitError, DeviceIOError, DeviceTimeout
from handeyed.gloves import GLOVE_MODELS, GloveModel
from handeyed.protocol import commands as c
from handeyed.protocol.events import NEED_DATA, ErrorReply, FrameDropped, Reply
from handeyed.protocol.host import HostCodec
from handeyed.records import LinkState, RawRecord

log = logging.getLogger(__name__)

BAUD = 115200
MODES = ("poll", "stream", "stream16")
#: Reconnect backoff: first retry after 50 ms, doubling, capped at 1 s (DESIGN §8).
BACKOFF_START_S = 0.05
BACKOFF_MAX_S = 1.0
#: Records buffered for a slow consumer before the oldest is dropped (10 s at 100 Hz).
QUEUE_LIMIT = 1000
#: Per-sensor sampling time of the glove (protocol notes §5), s.
SAMPLE_S = 0.25e-3
SAMPLE_S_FILTERED = 0.3756e-3
#: CG III 16-bit stream base rate (frames per second).
CG3_FPS = 30
#: How early the poll timer is set before each deadline (half the selector's 1 ms granularity).
TIMER_LEAD_S = 0.0005
#: Poll send times kept for :attr:`GloveDriver.poll_lateness_s`.
LATENESS_KEPT = 4096


@dataclass(frozen=True, slots=True)
class GloveInfo:
    """Who the glove says it is (from ``?G ?S ?R ?i ?V``).

    ``model`` is a :data:`handeyed.hand.GLOVE_MODELS` name, ``sensors`` the sensor names in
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

    ``frames`` records delivered; ``dropped`` records known lost (seq gaps); ``missed_slots``
    poll slots skipped because the previous poll was still outstanding; ``resyncs`` and
    ``dropped_bytes`` from the codec (summed over connections); ``reconnects`` successful reopens;
    ``timeouts`` polls or replies that got no answer in time; ``overflow`` records dropped because
    the consumer was too slow; ``unplugged_records`` records that said ``e g``.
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


class _Counters:
    def __init__(self) -> None:
        self.frames = 0
        self.dropped = 0
        self.missed_slots = 0
        self.resyncs = 0
        self.dropped_bytes = 0
        self.reconnects = 0
        self.timeouts = 0
        self.overflow = 0
        self.unplugged_records = 0
        self.too_fast_records = 0


class _Link(asyncio.Protocol):
    """One open port: feeds received bytes, stamped with the wall clock, into a HostCodec."""

    def __init__(self, driver: GloveDriver) -> None:
        self.driver = driver
        self.transport: asyncio.Transport | None = None
        self.lost: asyncio.Future[None] = asyncio.get_running_loop().create_future()

    def connection_made(self, transport: asyncio.BaseTransport) -> None:
        self.transport = transport  # type: ignore[assignment]

    def data_received(self, data: bytes) -> None:
        self.driver._on_bytes(self, data, time.time_ns())

    def connection_lost(self, exc: Exception | None) -> None:
        if not self.lost.done():
            self.lost.set_result(None)


def achievable_rate_hz(n_values: int, *, filtered: bool, record_bytes: int | None = None) -> float:
    """The highest 8-bit record rate a glove can keep (protocol notes §5), records/s.

    1/f = 10 × L / baud + N × d, with L the record length (default N + 2) and d the per-sensor
    sampling time (0.25 ms, or 0.3756 ms with the digital filter on).
    """
    length = n_values + 2 if record_bytes is None else record_bytes
    d = SAMPLE_S_FILTERED if filtered else SAMPLE_S
    return 1.0 / (10.0 * length / BAUD + n_values * d)


def period_words(rate_hz: float) -> tuple[int, int]:
    """``T`` words (w1, w2) for ``rate_hz``: period w1 × w2 / 115200 s, w1 ≤ 65535."""
    ticks = BAUD / rate_hz
    w2 = max(1, math.ceil(ticks / 65535))
    return max(1, round(ticks / w2)), w2


def stream16_settings(rate_hz: float) -> tuple[int, int]:
    """(multiplier 1..4, USB divider 1..9) whose 30 × k / d is closest to ``rate_hz``."""
    best = min(
        ((k, d) for k in range(1, 5) for d in range(1, 10)),
        key=lambda kd: (abs(CG3_FPS * kd[0] / kd[1] - rate_hz), kd[1]),
    )
    return best


def timecode_index(timecode: str, multiplier: int) -> int:
    """Sub-frame index since midnight of a ``HH:MM:SS:FF:nS`` timecode."""
    hh, mm, ss, ff, n = timecode[0:2], timecode[3:5], timecode[6:8], timecode[9:11], timecode[12]
    frames = ((int(hh) * 60 + int(mm)) * 60 + int(ss)) * CG3_FPS + int(ff)
    return frames * multiplier + int(n)


class GloveDriver:
    """A CyberGlove on a serial port. See the module docstring.

    ``port`` is a device path (or pyserial URL); ``model`` ``"auto"`` or a
    :data:`~handeyed.hand.GLOVE_MODELS` name; ``rate_hz`` records per second; ``mode`` one of
    :data:`MODES`; ``reply_timeout_s`` how long the glove may stay silent before the link is
    ``STALLED``; ``digital_filter`` ``None`` keeps the glove's filter on when ``rate_hz`` is
    achievable with it and turns it off otherwise; ``status_byte`` / ``timestamps`` put the
    status byte / device timestamp in 8-bit records (stream mode always turns timestamps on).
    """

    def __init__(
        self,
        port: str,
        model: str = "auto",
        rate_hz: float = 100.0,
        mode: str = "poll",
        *,
        on_state: Callable[[LinkState], None] | None = None,
        reply_timeout_s: float = 0.5,
        baud: int = BAUD,
        digital_filter: bool | None = None,
        status_byte: bool = False,
        timestamps: bool = False,
    ) -> None:
        if model != "auto" and model not in GLOVE_MODELS:
            raise DeviceInitError(
                f"{port}: unknown glove model {model!r} (known: auto, {', '.join(GLOVE_MODELS)})"
            )
        if mode not in MODES:
            raise DeviceInitError(f"{port}: unknown mode {mode!r} (known: {', '.join(MODES)})")
        if not rate_hz > 0:
            raise DeviceInitError(f"{port}: rate_hz must be positive, got {rate_hz}")
        self.port = port
        self.model = model
        self.rate_hz = float(rate_hz)
        self.mode = mode
        self.baud = baud
        self.reply_timeout_s = float(reply_timeout_s)
        self.digital_filter = digital_filter
        self.status_byte = status_byte
        self.timestamps = timestamps or mode == "stream"
        self._on_state = on_state
        self._state = LinkState.CLOSED
        self._info: GloveInfo | None = None
        self._n = _Counters()
        self._glove_connected = True
        self._link: _Link | None = None
        self._codec: HostCodec | None = None
        self._pending: deque[tuple[object, asyncio.Future[Reply]]] = deque()
        self._poll_waiter: asyncio.Future[RawRecord | None] | None = None
        self._queue: deque[RawRecord] = deque()
        self._queue_event = asyncio.Event()
        self._task: asyncio.Task[None] | None = None
        self._closing = False
        # Sequencing: the link-wide seq of the next record and what the last one was.
        self._next_seq = 0
        self._last_t_ns = 0
        self._last_position: int | None = None  # device ticks or timecode index, per connection
        self._period_ticks = 0  # 8-bit stream: device ticks per record
        self._multiplier = 1
        self._divider = 1
        self._poll_t0 = 0.0
        self._poll_slot = 0  # seq of the poll in flight: one per poll sent, plus outage slots
        self._last_poll_k: int | None = None
        self._last_record_mono = 0.0
        self._codec_totals = (0, 0)  # resyncs, dropped bytes of closed connections
        self._lateness: deque[float] = deque(maxlen=LATENESS_KEPT)

    # -- public surface --------------------------------------------------------------------------

    @property
    def info(self) -> GloveInfo:
        """The probed :class:`GloveInfo` (after :meth:`start`)."""
        if self._info is None:
            raise DeviceInitError(f"{self.port}: driver not started")
        return self._info

    @property
    def state(self) -> LinkState:
        return self._state

    @property
    def period_s(self) -> float:
        """The record period the driver asked for, s."""
        if self.mode == "stream16":
            return self._divider / (CG3_FPS * self._multiplier)
        return 1.0 / self.rate_hz

    @property
    def poll_lateness_s(self) -> tuple[float, ...]:
        """How late each recent ``G`` left after its absolute deadline, s (poll mode only).

        The loop's period jitter: 0 means the poll went out exactly on its slot; negative values
        (at most :data:`TIMER_LEAD_S`) are polls sent just before it.
        """
        return tuple(self._lateness)

    @property
    def stats(self) -> LinkStats:
        n = self._n
        resyncs, dropped_bytes = self._codec_counts()
        return LinkStats(
            state=self._state,
            frames=n.frames,
            dropped=n.dropped,
            missed_slots=n.missed_slots,
            resyncs=resyncs,
            dropped_bytes=dropped_bytes,
            reconnects=n.reconnects,
            timeouts=n.timeouts,
            overflow=n.overflow,
            unplugged_records=n.unplugged_records,
            too_fast_records=n.too_fast_records,
            glove_connected=self._glove_connected,
        )

    async def start(self) -> None:
        """Open the port, probe and configure the glove, and start delivering records.

        Raises :class:`DeviceInitError` (port cannot be opened, wrong glove) or
        :class:`DeviceTimeout` (the glove does not answer); the port is closed again then.
        """
        if self._task is not None:
            return
        self._closing = False
        try:
            await self._connect()
        except BaseException:
            await self._drop_link()
            self._set_state(LinkState.CLOSED)
            raise
        self._task = asyncio.get_running_loop().create_task(self._supervise(), name="glove-link")

    async def records(self) -> AsyncIterator[RawRecord]:
        """Records as they arrive, across reconnects, until :meth:`close`."""
        while True:
            while self._queue:
                yield self._queue.popleft()
            if self._closing or self._task is None:
                return
            self._queue_event.clear()
            await self._queue_event.wait()

    async def close(self) -> None:
        """Stop streaming (Ctrl-C), close the port; returns within about a second."""
        self._closing = True
        self._queue_event.set()
        task, self._task = self._task, None
        if task is not None:
            task.cancel()
            with contextlib.suppress(asyncio.CancelledError, Exception):
                await asyncio.wait_for(task, 0.4)
        link = self._link
        if link is not None and link.transport is not None and self.mode != "poll":
            with contextlib.suppress(Exception):
                link.transport.write(c.encode(c.Stop()))
        await self._drop_link()
        self._set_state(LinkState.CLOSED)

    # -- connection ------------------------------------------------------------------------------

    async def _open(self) -> _Link:
        import serial
        import serial_asyncio_fast

        loop = asyncio.get_running_loop()
        try:
            transport, link = await serial_asyncio_fast.create_serial_connection(
                loop, lambda: _Link(self), self.port, baudrate=self.baud
            )
        except (serial.SerialException, OSError, ValueError) as err:
            raise DeviceInitError(f"{self.port}: cannot open the serial port: {err}") from err
        assert isinstance(link, _Link)
        link.transport = transport  # connection_made may only run on the next loop iteration
        port = getattr(transport, "serial", None)
        if port is not None:
            # Stale bytes from before we opened (a glove still streaming) would only be resynced.
            with contextlib.suppress(Exception):
                port.reset_input_buffer()
        return link

    async def _connect(self) -> None:
        """Open, probe, configure, begin delivery (one connection)."""
        self._set_state(LinkState.CONNECTING)
        link = await self._open()
        self._link = link
        self._codec = HostCodec()
        self._last_position = None
        self._set_state(LinkState.PROBING)
        # A glove left streaming by an earlier host would drown the probe: stop it first.
        await self._settle_stop()
        info = await self._probe()
        if self._info is not None and (info.model, info.hand) != (
            self._info.model,
            self._info.hand,
        ):
            log.warning("%s: a different glove came back: %s (was %s)", self.port, info, self._info)
        self._info = info
        self._codec = HostCodec(n_sensors=info.n_sensors)
        await self._configure(info)
        self._last_record_mono = time.monotonic()
        self._set_state(LinkState.STREAMING)

    async def _drop_link(self) -> None:
        link, self._link = self._link, None
        self._fail_pending(DeviceIOError(f"{self.port}: port closed"))
        self._save_codec_counts()
        if link is not None and link.transport is not None:
            link.transport.close()
            with contextlib.suppress(asyncio.TimeoutError, asyncio.CancelledError):
                await asyncio.wait_for(asyncio.shield(link.lost), 0.4)

    def _save_codec_counts(self) -> None:
        codec, self._codec = self._codec, None
        if codec is not None:
            r, b = self._codec_totals
            self._codec_totals = (r + codec.resyncs, b + codec.dropped_bytes)

    def _codec_counts(self) -> tuple[int, int]:
        r, b = self._codec_totals
        if self._codec is not None:
            r, b = r + self._codec.resyncs, b + self._codec.dropped_bytes
        return r, b

    async def _settle_stop(self) -> None:
        """Send Ctrl-C and wait for its echo, on a fresh codec.

        What the current codec counted so far stands; the bytes of a stream cut short by the
        stop are not the glove's fault, so the codec that sees them is replaced again after.
        """
        self._save_codec_counts()
        n_sensors = self._info.n_sensors if self._info else 22
        self._codec = HostCodec(n_sensors=n_sensors)
        with contextlib.suppress(DeviceTimeout):
            await self._request(c.Stop(), timeout=min(self.reply_timeout_s, 0.3))
        self._codec = HostCodec(n_sensors=n_sensors)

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
            port=self.port,
        )

    def _decide_model(self, n_sensors: int, text: str) -> str:
        if n_sensors not in (18, 22):
            raise DeviceInitError(
                f"{self.port}: glove reports {n_sensors} sensors (expected 18 or 22)"
            )
        cg3 = "CyberGlove III" in text or text.startswith("CG3")
        detected = "cg3" if cg3 else f"cg2-{n_sensors}"
        if self.model == "auto":
            return detected
        if GLOVE_MODELS[self.model].n_sensors != n_sensors:
            raise DeviceInitError(
                f"{self.port}: configured model {self.model} has "
                f"{GLOVE_MODELS[self.model].n_sensors} sensors, the glove reports {n_sensors}"
            )
        return self.model

    async def _configure(self, info: GloveInfo) -> None:
        gm: GloveModel = GLOVE_MODELS[info.model]
        if self.mode == "stream16":
            if gm.generation != 3:
                raise DeviceInitError(
                    f"{self.port}: mode stream16 needs a CyberGlove III, found {info.model}"
                )
            self._multiplier, self._divider = stream16_settings(self.rate_hz)
            digits = f"{self._multiplier}010{1}{self._divider}1"
            await self._request(c.StreamSettings(digits))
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
                self.port, self.rate_hz, top,
            )  # fmt: skip
        if self.mode == "stream":
            # Clamped to what the glove can keep, a hair below so rounding never makes the
            # period too short (the glove would flag every record "e s").
            w1, w2 = period_words(min(self.rate_hz, top * 0.999))
            self._period_ticks = w1 * w2
            await self._request(c.SetPeriod(w1, w2))
            self._send(c.StartStream())

    # -- requests --------------------------------------------------------------------------------

    def _send(self, cmd: c.Command) -> None:
        link, codec = self._link, self._codec
        if link is None or link.transport is None or link.transport.is_closing() or codec is None:
            raise DeviceIOError(f"{self.port}: port is not open")
        link.transport.write(codec.send(cmd))

    async def _request(self, cmd: c.Command, timeout: float | None = None) -> Reply:
        """Send ``cmd`` and wait for its reply (``DeviceTimeout`` after ``timeout``)."""
        fut: asyncio.Future[Reply] = asyncio.get_running_loop().create_future()
        self._pending.append((cmd, fut))
        try:
            self._send(cmd)
            return await asyncio.wait_for(fut, self.reply_timeout_s if timeout is None else timeout)
        except TimeoutError:
            self._n.timeouts += 1
            self._abandon(cmd)
            raise DeviceTimeout(
                f"{self.port}: no reply to {type(cmd).__name__} within "
                f"{self.reply_timeout_s if timeout is None else timeout:.2f} s"
            ) from None
        finally:
            with contextlib.suppress(ValueError):
                self._pending.remove((cmd, fut))

    def _abandon(self, cmd: c.Command) -> None:
        """Stop the codec waiting for ``cmd``'s reply, so later replies line up again."""
        codec = self._codec
        if codec is not None and codec.pending and codec.pending[0] == cmd:
            codec.abandon_oldest()

    def _fail_pending(self, err: Exception) -> None:
        for _, fut in self._pending:
            if not fut.done():
                fut.set_exception(err)
        self._pending.clear()
        if self._poll_waiter is not None and not self._poll_waiter.done():
            self._poll_waiter.set_result(None)

    # -- bytes in --------------------------------------------------------------------------------

    def _on_bytes(self, link: _Link, data: bytes, t_ns: int) -> None:
        codec = self._codec
        if link is not self._link or codec is None:
            return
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
                log.debug("%s: %s", self.port, event)
                if event.command is not None:
                    self._on_lost_reply(event.command)

    def _on_reply(self, event: Reply | ErrorReply) -> None:
        for i, (cmd, fut) in enumerate(self._pending):
            if cmd == event.command and not fut.done():
                del self._pending[i]
                if isinstance(event, Reply):
                    fut.set_result(event)
                else:
                    from handeyed.errors import DeviceReportedError

                    fut.set_exception(DeviceReportedError(event.code, f"{self.port}: {event}"))
                return

    def _on_lost_reply(self, cmd: object) -> None:
        if (
            isinstance(cmd, c.Poll)
            and self._poll_waiter is not None
            and not self._poll_waiter.done()
        ):
            self._poll_waiter.set_result(None)  # damaged: poll again at the next slot

    def _on_record(self, record: RawRecord) -> None:
        self._last_record_mono = time.monotonic()
        if self.mode == "poll":
            waiter = self._poll_waiter
            if waiter is None or waiter.done():
                return  # a late answer to a poll already given up on
            seq = self._poll_slot
            waiter.set_result(record)
        else:
            seq = self._stream_seq(record)
        gap = seq - self._next_seq
        if gap < 0:  # never reuse a seq (a timecode repeated, or a clock step)
            seq, gap = self._next_seq, 0
        self._n.dropped += gap
        self._next_seq = seq + 1
        self._last_t_ns = record.t_ns
        if "s" in record.errors:
            self._n.too_fast_records += 1
        if "g" in record.errors:
            self._n.unplugged_records += 1
            if self._glove_connected:
                log.warning("%s: the glove is unplugged from its box", self.port)
            self._glove_connected = False
            self._set_state(LinkState.STALLED)
            return
        if not self._glove_connected:
            log.info("%s: the glove is plugged in again", self.port)
            self._glove_connected = True
        self._set_state(LinkState.STREAMING)
        self._deliver(replace(record, seq=seq))

    def _stream_seq(self, record: RawRecord) -> int:
        """The link seq of a stream record, from its device clock (exact) or the host clock."""
        position: int | None = None
        step = 1
        if self.mode == "stream16" and record.timecode:
            position = timecode_index(record.timecode, self._multiplier)
            step = self._divider
            wrap = 86400 * CG3_FPS * self._multiplier
        elif record.device_ticks is not None and self._period_ticks:
            position = record.device_ticks
            step = self._period_ticks
            wrap = 1 << 32
        last, self._last_position = self._last_position, position
        if last is None or position is None:
            if not self._last_t_ns:
                return self._next_seq
            # First record on this connection: count the records the elapsed time would hold.
            periods = round((record.t_ns - self._last_t_ns) / 1e9 / self.period_s)
            return self._next_seq + max(0, periods - 1)
        steps = round(((position - last) % wrap) / step)
        # steps == 0: a repeated timecode (real CG III streams do this), not a lost record.
        return self._next_seq + max(steps, 1) - 1

    def _deliver(self, record: RawRecord) -> None:
        self._n.frames += 1
        if len(self._queue) >= QUEUE_LIMIT:
            self._queue.popleft()
            self._n.overflow += 1
        self._queue.append(record)
        self._queue_event.set()

    def _set_state(self, state: LinkState) -> None:
        if state is self._state:
            return
        self._state = state
        log.debug("%s: link %s", self.port, state.value)
        if self._on_state is not None:
            try:
                self._on_state(state)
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
                log.debug("%s: %s", self.port, err)
            if self._closing:
                return
            log.warning("%s: port lost; reconnecting", self.port)
            self._set_state(LinkState.DISCONNECTED)
            await self._drop_link()

    async def _reconnect(self) -> None:
        backoff = BACKOFF_START_S
        while not self._closing:
            try:
                await self._connect()
            except DeviceError as err:
                log.debug("%s: reconnect failed: %s", self.port, err)
                await self._drop_link()
                self._set_state(LinkState.DISCONNECTED)
                await asyncio.sleep(backoff)
                backoff = min(backoff * 2, BACKOFF_MAX_S)
                continue
            self._n.reconnects += 1
            log.info("%s: reconnected", self.port)
            return

    async def _poll_until_lost(self, link: _Link) -> None:
        """Poll on absolute deadlines until the port is lost (returns) or close."""
        loop = asyncio.get_running_loop()
        period = 1.0 / self.rate_hz
        if not self._poll_t0:
            self._poll_t0 = loop.time()
            k = 0
        else:
            # Resume the same schedule after a reconnect: the slots spent away are gaps.
            k = math.floor((loop.time() - self._poll_t0) / period) + 1
            if self._last_poll_k is not None:
                self._poll_slot += max(0, k - self._last_poll_k - 1)
        while not link.lost.done():
            deadline = self._poll_t0 + k * period
            # The selector rounds its timeout up to whole ms, so a timer fires 0..1 ms late;
            # aiming half a ms early centres the send on the deadline (±0.5 ms).
            delay = deadline - TIMER_LEAD_S - loop.time()
            if delay > 0:
                await asyncio.wait([link.lost], timeout=delay)
                if link.lost.done():
                    break
            if self._last_poll_k is not None:
                self._poll_slot += 1
            self._last_poll_k = k
            waiter: asyncio.Future[RawRecord | None] = loop.create_future()
            self._poll_waiter = waiter
            self._send(c.Poll())
            self._lateness.append(loop.time() - deadline)
            # One poll outstanding at a time (the glove answers in order): a slow answer makes
            # the following slots missed, a damaged one is reported by the codec at once
            # (FrameDropped), and only silence for reply_timeout_s gives the poll up.
            both: list[asyncio.Future[Any]] = [waiter, link.lost]
            await asyncio.wait(
                both, timeout=self.reply_timeout_s, return_when=asyncio.FIRST_COMPLETED
            )
            self._poll_waiter = None
            if not waiter.done():
                waiter.cancel()
                if not link.lost.done():
                    self._abandon(c.Poll())
                    self._n.timeouts += 1
                    self._set_state(LinkState.STALLED)
            # The next slot is the one whose window [deadline, deadline + period) we are in or
            # before: a poll that is a little late still serves its slot; a slot whose whole
            # window has passed is skipped and counted, never made up with a burst.
            current = math.floor((loop.time() - self._poll_t0) / period)
            nxt = max(k + 1, current)
            self._n.missed_slots += nxt - k - 1
            k = nxt
        raise DeviceIOError(f"{self.port}: port closed")

    async def _watch_stream(self, link: _Link) -> None:
        """Watch a stream; after ``reply_timeout_s`` of silence, STALLED, then restart it."""
        while not link.lost.done():
            await asyncio.wait([link.lost], timeout=self.reply_timeout_s / 2)
            if link.lost.done():
                break
            if time.monotonic() - self._last_record_mono < self.reply_timeout_s:
                continue
            self._set_state(LinkState.STALLED)
            self._n.timeouts += 1
            try:
                await self._settle_stop()
                info = await self._probe()
                self._codec = HostCodec(n_sensors=info.n_sensors)
                self._last_position = None
                await self._configure(info)
                self._last_record_mono = time.monotonic()
            except DeviceTimeout:
                continue  # still silent: try again after another timeout
            except DeviceIOError:
                break
        raise DeviceIOError(f"{self.port}: port closed")


async def probe(port: str, timeout_s: float = 1.0) -> GloveInfo:
    """Open ``port``, ask the glove who it is, close.

    Raises :class:`DeviceInitError` (no such port, not a glove) or :class:`DeviceTimeout`.
    """
    driver = GloveDriver(port, reply_timeout_s=timeout_s)
    try:
        driver._set_state(LinkState.CONNECTING)
        driver._link = await driver._open()
        driver._codec = HostCodec()
        await driver._settle_stop()
        return await driver._probe()
    finally:
        await driver._drop_link()


__all__ = [
    "GloveDriver",
    "GloveInfo",
    "LinkStats",
    "MODES",
    "achievable_rate_hz",
    "period_words",
    "probe",
    "stream16_settings",
    "timecode_index",
]
