"""The emulated CyberGlove itself (II 18/22 sensors, III), on a clock, without I/O.

A :class:`GloveDevice` is the glove's behaviour: it parses host bytes with the device-side codec
(:class:`handeyed.protocol.device.DeviceCodec`), answers as the real glove does (protocol notes
§10 checklist), keeps its settings, streams on absolute deadlines and paces every byte like a
115200-baud line (:class:`~handeyed.emulator.pty.LinePacer`), with the glove's per-sensor
sampling time before each record (§5). Sensor counts come from a synthetic subject wearing the
glove, moving as a :class:`~handeyed.emulator.motion.MotionGenerator` says, so the true joint
angles behind every record are known (:meth:`GloveDevice.truth_at`).

It moves no bytes itself. A transport drives it: :class:`handeyed.emulator.glove.EmulatedGlove`
serves it on a real pty from a thread, :class:`handeyed.emulator.virtual.VirtualGlove` joins it
to a host codec in-process on the event loop. A transport feeds host bytes to
:meth:`~GloveDevice.receive`, calls :meth:`~GloveDevice.service` when
:meth:`~GloveDevice.next_wakeup_ns` comes, and implements ``_write`` (bytes to the host),
``_link_up`` and ``_wake`` (the schedule changed). All times are the ``clock``'s monotonic ns;
wall times (``t_ns`` of the truth) are its wall ns.

Everything that touches the glove's state runs under ``_lock``; the test hooks
(:meth:`~GloveDevice.inject`, :meth:`~GloveDevice.stall`, :meth:`~GloveDevice.unplug` …) take
the lock, change a field and wake the transport.
"""

from __future__ import annotations

import bisect
import dataclasses
import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from handeyed.clock import SYSTEM_CLOCK, Clock
from handeyed.emulator.motion import MotionGenerator
from handeyed.emulator.pty import LinePacer
from handeyed.emulator.settings import GloveSettings
from handeyed.emulator.subject import Subject
from handeyed.errors import ConfigError
from handeyed.gloves import BAUD, CG3_BASE_FPS, FIRMWARE_VERSION, glove_model
from handeyed.protocol import commands as c
from handeyed.protocol.device import (
    DeviceCodec,
    encode_ack,
    encode_ascii_record,
    encode_control_reply,
    encode_error,
    encode_record8,
    encode_record16,
    encode_reply_query,
    encode_text_reply,
    timecode_for,
)
from handeyed.protocol.events import NEED_DATA
from handeyed.protocol.frames import TICKS_PER_SECOND

log = logging.getLogger(__name__)

#: How long Ctrl-R takes before the glove answers (real CG II: ~1.75 s; §10.3 asks < 200 ms so
#: VTI's 350 ms budget holds).
RESTART_NS = 50_000_000
#: Records of truth kept by default (~40 s at 100 Hz).
TRUTH_CAPACITY = 4096


@dataclass(slots=True)
class EmittedRecord:
    """One data record the emulator sent, with the truth behind it.

    ``sample_ns`` is the wall clock (the device clock's ``time_ns``) when the sensors were sampled,
    ``sent_ns`` the wall clock right after its last byte was written to the pty (0 until then;
    set once by the loop thread), ``angles`` the subject's true joint angles (radians,
    :data:`handeyed.hand.JOINT_NAMES` order), ``sensors`` the counts sent, ``kind`` ``"G"``,
    ``"S"``, ``"g"`` or ``"16"``.
    """

    index: int
    kind: str
    sample_ns: int
    angles: np.ndarray = field(repr=False)
    sensors: tuple[int, ...]
    sent_ns: int = 0


class GloveDevice:
    """An emulated CyberGlove; see the module docstring. Subclasses are its transports.

    ``model`` is ``"cg2-18"``, ``"cg2-22"`` or ``"cg3"``; ``subject`` a synthetic subject
    (default :meth:`Subject.default`), ``motion`` its motion (default
    ``MotionGenerator(subject, seed)``); ``paced=False`` is a stress mode: no line pacing and no
    sampling time (the ``T`` stream period is still honoured). ``seed`` seeds the sensor noise;
    ``clock`` gives the time.
    """

    def __init__(
        self,
        model: str = "cg2-22",
        subject: Subject | None = None,
        *,
        motion: MotionGenerator | None = None,
        paced: bool = True,
        seed: int = 0,
        truth_capacity: int = TRUTH_CAPACITY,
        clock: Clock = SYSTEM_CLOCK,
    ) -> None:
        try:
            self.model = glove_model(model)
        except KeyError as err:
            raise ConfigError(str(err.args[0]), key="model") from None
        self.subject = subject if subject is not None else Subject.default()
        self.motion = motion if motion is not None else MotionGenerator(self.subject, seed)
        self.paced = paced
        self.clock = clock
        self._rng = np.random.default_rng(seed)
        self._lock = threading.RLock()
        self._settings = self._power_up()
        self._codec = DeviceCodec()
        self._pacer = LinePacer(BAUD, paced=paced)
        self._t0_mono = clock.monotonic_ns()
        self._t0_wall = clock.time_ns()
        self._truth: deque[EmittedRecord] = deque(maxlen=truth_capacity)
        self._n_emitted = 0
        # Stream state: None, "S" (8-bit), "16" (CG III 16-bit) or "s" (ASCII stream).
        self._streaming: str | None = None
        self._next_due = 0  # monotonic ns of the next stream record
        self._stream_k = 0
        self._stream_t0 = 0
        self._restart_due = 0  # monotonic ns when a pending Ctrl-R reply goes out, else 0
        self._stall_until = 0
        self._drop_bytes = 0
        self._plugged = True
        self._clock0_s = 0.0  # glove clock (s since midnight) at the 16-bit stream start
        self._partial16 = b""  # tail of input while 16-bit streaming, to spot "!!!"
        self.stats = {"commands": 0, "unknown": 0, "overrun_bytes": 0, "records": 0}

    # -- what a transport implements -------------------------------------------------------------

    def _write(self, data: bytes) -> int:
        """Hand ``data`` to the host now; returns how many bytes were taken (the rest is lost)."""
        raise NotImplementedError

    def _link_up(self) -> bool:
        """True while the host side of the line exists (a pty, a virtual link)."""
        raise NotImplementedError

    def _wake(self) -> None:
        """The schedule changed (a hook was called): call :meth:`service` soon."""
        raise NotImplementedError

    # -- what a transport calls ------------------------------------------------------------------

    def receive(self, data: bytes) -> None:
        """Bytes from the host, arriving now."""
        with self._lock:
            self._on_input(data, self.clock.monotonic_ns())

    def service(self) -> None:
        """Do what is due now: stream records, send replies whose time has come."""
        with self._lock:
            self._tick(self.clock.monotonic_ns())

    def next_wakeup_ns(self) -> int | None:
        """Monotonic ns at which :meth:`service` has work, or None (wait for host bytes)."""
        with self._lock:
            now = self.clock.monotonic_ns()
            wait = self._timeout(now)
            return None if wait is None else now + round(wait * 1e9)

    def _line_lost(self) -> None:
        """The port disappeared: streams stop, nothing queued is sent, the parser starts over."""
        self._streaming = None
        self._pacer.clear()
        self._codec = DeviceCodec()

    # -- public surface --------------------------------------------------------------------------

    @property
    def settings(self) -> GloveSettings:
        """A snapshot of the current settings."""
        with self._lock:
            return dataclasses.replace(self._settings)

    def emitted(self) -> list[EmittedRecord]:
        """The data records kept in the truth buffer, oldest first."""
        with self._lock:
            return list(self._truth)

    def truth_at(self, t_ns: int) -> np.ndarray | None:
        """The true joint angles (radians) of the last record sampled at or before ``t_ns``.

        ``t_ns`` is the wall clock (``time.time_ns()``), as in :attr:`RawRecord.t_ns`; ``None``
        when no record that old is kept.
        """
        with self._lock:
            times = [r.sample_ns for r in self._truth]
            i = bisect.bisect_right(times, t_ns) - 1
            return None if i < 0 else self._truth[i].angles.copy()

    def pose_at(self, t_ns: int) -> np.ndarray:
        """The subject's true pose (radians) at wall time ``t_ns``, record or not."""
        return np.asarray(self.motion.pose_at(self._t_s(t_ns - self._t0_wall + self._t0_mono)))

    def now_s(self) -> float:
        """The emulator's motion clock: seconds since construction (what ``pose_at`` takes)."""
        return self._t_s(self.clock.monotonic_ns())

    def hold(self, pose: np.ndarray | None, *, transition_s: float = 0.0) -> None:
        """Hold the subject's hand at ``pose`` (25 radians), or resume free motion with None."""
        with self._lock:
            self.motion.hold(pose, t_s=self.now_s() if transition_s > 0 else None,
                             transition_s=transition_s)  # fmt: skip

    def follow(self, trajectory: Callable[[float], np.ndarray], *,
               transition_s: float = 0.3) -> None:  # fmt: skip
        """Move the subject's hand along ``trajectory(seconds from now)`` (25 radians) until
        :meth:`hold` (see :meth:`MotionGenerator.follow`)."""
        with self._lock:
            self.motion.follow(trajectory, t_s=self.now_s(), transition_s=transition_s)

    # -- test hooks ------------------------------------------------------------------------------

    def inject(self, data: bytes) -> None:
        """Put ``data`` (garbage) on the line now, between whatever the glove sends."""
        with self._lock:
            self._pacer.send(bytes(data), self.clock.monotonic_ns())
        self._wake()

    def drop_next_bytes(self, n: int) -> None:
        """Lose the next ``n`` bytes the glove sends (line noise eating a record)."""
        with self._lock:
            self._drop_bytes += int(n)

    def stall(self, seconds: float) -> None:
        """Stop answering (and streaming) for ``seconds``; input meanwhile is ignored."""
        with self._lock:
            self._stall_until = self.clock.monotonic_ns() + int(seconds * 1e9)
        self._wake()

    def unplug(self) -> None:
        """Unplug the glove from its box: ``?G`` reports 1, records carry ``e g``."""
        with self._lock:
            self._plugged = False

    def replug(self) -> None:
        with self._lock:
            self._plugged = True

    # -- the engine ------------------------------------------------------------------------------

    def _t_s(self, mono_ns: int) -> float:
        return (mono_ns - self._t0_mono) / 1e9

    def _wall(self, mono_ns: int) -> int:
        return mono_ns - self._t0_mono + self._t0_wall

    def _timeout(self, now: int) -> float | None:
        """Seconds until the next thing the loop must do by itself, or None (wait for input)."""
        due = [t for t in (self._pacer.next_due(), self._restart_due or None) if t is not None]
        if self._streaming is not None and self._link_up():
            due.append(self._next_due)
        if self._stall_until > now:
            due = [max(t, self._stall_until) for t in due] or [self._stall_until]
        if not due:
            return None
        return max(0.0, (min(due) - now) / 1e9)

    def _stalled(self, now: int) -> bool:
        return self._stall_until > now

    def _on_input(self, data: bytes, now: int) -> None:
        if self._stalled(now) or self._restart_due:
            return  # a stalled or rebooting glove hears nothing
        if self._streaming is not None:
            data = self._scan_while_streaming(data, now)
            if not data:
                return
        self._codec.receive_data(data)
        while True:
            event = self._codec.next_event()
            if event is NEED_DATA:
                break
            self.stats["commands"] += 1
            if self._streaming is not None and not isinstance(event, c.Stop | c.StopStream16):
                continue  # commands queued behind a stream start are ignored (§10.4)
            self._handle(event, now)

    def _scan_while_streaming(self, data: bytes, now: int) -> bytes:
        """While streaming, only a stop is heard: Ctrl-C, ``^c``, or ``!!!`` (16-bit).

        Returns the bytes after the stop, to be parsed as commands.
        """
        buf = self._partial16 + data
        stops = [i for i in (buf.find(b"\x03"), buf.find(b"^c")) if i >= 0]
        bang = buf.find(b"!!!") if self._streaming == "16" else -1
        if bang >= 0:
            stops.append(bang)
        if not stops:
            self._partial16 = buf[-2:]  # a "!!" or "^" split across reads
            return b""
        i = min(stops)
        length = 3 if i == bang else 2 if buf.startswith(b"^c", i) else 1
        self._partial16 = b""
        self._stop(now)
        return buf[i + length :]

    def _stop(self, now: int) -> None:
        self._streaming = None
        self._send(encode_control_reply(c.STOP_BYTE), now)

    def _send(self, data: bytes, ready: int, on_sent: Any = None) -> int:
        return self._pacer.send(data, ready, on_sent)

    def _tick(self, now: int) -> None:
        if self._stalled(now):
            return
        if self._stall_until:
            # A stall just ended: the glove sent nothing meanwhile; resume at the next slot.
            self._stall_until = 0
            self._skip_to(now)
        if self._restart_due and now >= self._restart_due:
            self._restart_due = 0
            self._send(encode_control_reply(c.RESTART_BYTE, crlf=True), now)
        if self._streaming is not None and self._link_up() and now >= self._next_due:
            self._stream_record(now)
        self._flush(now)

    def _flush(self, now: int) -> None:
        for chunk in self._pacer.pop_due(now):
            data = chunk.data
            if self._drop_bytes:
                k = min(self._drop_bytes, len(data))
                self._drop_bytes -= k
                data = data[k:]
            if data and self._link_up():
                written = self._write(data)
                if written < len(data):
                    # The host is not reading and the pty buffer is full: a real host UART
                    # overruns and loses these bytes.
                    self.stats["overrun_bytes"] += len(data) - written
            if chunk.on_sent is not None:
                chunk.on_sent(self.clock.time_ns())

    # -- records ---------------------------------------------------------------------------------

    def _sample(self, now: int, high_res: bool = False) -> tuple[np.ndarray, np.ndarray]:
        """Sample the subject at monotonic ``now``: (counts in record order, true angles)."""
        angles = np.asarray(self.motion.pose_at(self._t_s(now)), dtype=float)
        counts = np.asarray(
            self.subject.sensor_counts(angles, self.model, self._rng, high_res=high_res)
        )
        if not self._plugged:
            # No glove on the box: the channels read their floor (the record says ``e g``).
            counts = np.zeros_like(counts) if high_res else np.ones_like(counts)
        return counts, angles

    def _emit(
        self,
        kind: str,
        sampled: int,
        angles: np.ndarray,
        values: tuple[int, ...],
        data: bytes,
        ready: int,
    ) -> None:
        """Queue a data record and keep its truth; its send time is filled in once written."""
        record = EmittedRecord(self._n_emitted, kind, self._wall(sampled), angles, values)
        self._n_emitted += 1
        self._truth.append(record)
        self.stats["records"] += 1

        def on_sent(wall_ns: int) -> None:
            record.sent_ns = wall_ns

        self._send(data, ready, on_sent)

    def _record8(self, head: str, now: int) -> tuple[bytes, int]:
        """An 8-bit record sampled from ``now``: the bytes and when they are ready to send."""
        s = self._settings
        start = self._pacer.busy_until(now) if self.paced else now
        ready = start + (s.sample_ns() if self.paced else 0)
        counts, angles = self._sample(start)
        idx = s.value_indices()
        values = tuple(int(v) for v in np.clip(counts[idx], 1, 255))
        errors: list[str] = []
        if head == "S" and self._too_fast():
            errors.append("s")
        if not self._plugged:
            errors.append("g")
        ticks = None
        if s.timestamp:
            ticks = ((start - self._t0_mono) * TICKS_PER_SECOND // 1_000_000_000) & 0xFFFFFFFF
        status = s.status(self._plugged) if s.status_byte else None
        data = encode_record8(head, values, ticks=ticks, status=status, errors=tuple(errors))
        self._emit(head, start, angles, values, data, ready)
        return data, ready

    def _too_fast(self) -> bool:
        s = self._settings
        period = s.period_ns()
        return self.paced and 0 < period < s.min_period_ns()

    def _skip_to(self, now: int) -> None:
        """Move a running stream's schedule to its first slot at or after ``now``."""
        if self._streaming is None or self._next_due >= now:
            return
        period = (
            self._settings.stream16_period_ns()
            if self._streaming == "16"
            else (self._settings.period_ns())
        )
        if period <= 0:
            self._next_due = now
            return
        self._stream_k = -(-(now - self._stream_t0) // period)
        self._next_due = self._stream_t0 + self._stream_k * period

    def _stream_record(self, now: int) -> None:
        s = self._settings
        # Sample at the record's scheduled time, not when this thread woke up, so the wire
        # timeline (and the device timestamps) do not carry the host's scheduling jitter.
        due = self._next_due
        if self._streaming == "S":
            self._record8("S", due)
            period = s.period_ns()
        elif self._streaming == "s":
            self._ascii_record(due)
            period = s.period_ns()
        else:
            self._record16(due)
            period = s.stream16_period_ns()
        self._stream_k += 1
        if period <= 0:
            # "As fast as possible": the next record is sampled as soon as the line is free.
            self._next_due = self._pacer.busy_until(now) if self.paced else now
            return
        due = self._stream_t0 + self._stream_k * period
        free = self._pacer.busy_until(due) if self.paced else due
        if free > due + period:
            # Absolute deadlines. A period shorter than the glove can keep leaves the line busy
            # past the next slot: skip the slots it covers (the glove samples when it can).
            # Being late because this thread was descheduled is not such a case: the record is
            # still sampled at its slot and the wire timeline stays ideal.
            self._stream_k = -(-(free - self._stream_t0) // period)
            due = self._stream_t0 + self._stream_k * period
        self._next_due = due

    def _record16(self, now: int) -> None:
        s = self._settings
        counts, angles = self._sample(now, high_res=True)
        values = tuple(int(v) for v in np.clip(counts, 0, 4095))
        # Sub-frame position of this sample within the 30 fps frames (§4.3).
        g = self._stream_k * s.usb_divider
        frame, sub = divmod(g, s.multiplier)
        clock_s = self._clock0_s + (frame + 0.5) / CG3_BASE_FPS  # mid-frame: no float edge
        data = encode_record16(timecode_for(clock_s, sub), values)
        if s.usb_enabled:
            self._emit("16", now, angles, values, data, now)

    def _ascii_record(self, now: int) -> None:
        s = self._settings
        start = self._pacer.busy_until(now) if self.paced else now
        ready = start + (s.sample_ns() if self.paced else 0)
        counts, angles = self._sample(start)
        values = tuple(int(v) for v in np.clip(counts[s.value_indices()], 1, 255))
        data = encode_ascii_record(values)
        if self._streaming == "s":
            data = b"s" + data[1:]  # an ASCII stream record is headed by its command letter
        self._emit("g", start, angles, values, data, ready)

    # -- commands --------------------------------------------------------------------------------

    def _power_up(self) -> GloveSettings:
        return GloveSettings(
            self.model, right_hand=getattr(self.subject, "hand", "right") != "left"
        )

    def _start_stream(self, kind: str, now: int) -> None:
        self._streaming = kind
        self._stream_k = 0
        start = self._pacer.busy_until(now) if self.paced else now
        self._stream_t0 = start
        self._next_due = start
        if kind == "16":
            # The glove clock reads the host's local time of day, aligned to a 30 fps frame.
            lt = time.localtime(self.clock.time_ns() / 1e9)
            self._clock0_s = float(lt.tm_hour * 3600 + lt.tm_min * 60 + lt.tm_sec)

    def _handle(self, cmd: object, now: int) -> None:
        s = self._settings
        send = self._send
        match cmd:
            case c.Poll():
                self._record8("G", now)
            case c.StartStream():
                self._start_stream("S", now)
            case c.Stop():
                self._stop(now)
            case c.Restart():
                self._streaming = None
                self._settings = self._power_up()
                self._restart_due = now + RESTART_NS
            case c.Reinit():
                send(encode_control_reply(c.REINIT_BYTE), now)
            case c.Query(letter=letter):
                send(self._query(letter), now)
            case c.SetFlag(letter=letter, on=on):
                s.set_flag(letter, on)
                send(encode_ack(letter), now)
            case c.SetMask(mask=mask):
                s.mask = mask
                self._codec.n_values = len(s.value_indices())
                send(encode_ack("M"), now)
            case c.SetCount(n=n):
                s.count = n
                self._codec.n_values = len(s.value_indices())
                send(encode_ack("N"), now)
            case c.SetParameters(flags=flags):
                s.apply_parameters(flags)
                send(encode_ack("P"), now)
            case c.SetPeriod(w1=w1, w2=w2):
                s.w1, s.w2 = w1, w2
                send(encode_ack("T"), now)
            case c.SetBaud(code=code):
                s.baud_code = code  # acknowledged; the pty has no baud rate to change
                send(encode_ack("B"), now)
            case c.BatteryVoltage() if self.model.generation == 3:
                send(encode_text_reply(b"V", "7445Volts\r\n"), now)
            case c.ClearCts() if self.model.generation == 2:
                send(encode_ack("z"), now)
            case c.ControlMode(letter=letter):
                send(encode_text_reply(b"^" + letter.encode("latin-1"), "\r\n"), now)
            case c.WriteEeprom():
                send(encode_ack("E"), now)  # acknowledged, never acted on
            case c.Actuate():
                send(encode_ack("A"), now)
            case c.UnknownCommand(byte=byte, args=args) if args and chr(byte) in "AC":
                send(encode_ack(chr(byte)), now)  # CyberTouch pairs, pot calibration: acknowledged
            case c.LevelOne(text=text) if self.model.generation == 3:
                self._level_one(text)
                send(b"1" + text.encode("latin-1") + b"\x00", now)
            case c.StreamSettings(digits=d) if self.model.generation == 3:
                s.multiplier, s.usb_enabled, s.usb_divider = int(d[0]), d[2] == "1", int(d[5])
                send(b"1E" + d.encode("ascii") + b"\x00", now)
            case c.StartStream16() if self.model.generation == 3:
                send(b"1S", now)
                self._start_stream("16", now)
            case c.Ascii() as a if self.model.generation == 2:
                send(self._ascii(a, now), now)
            case c.AsciiPoll() if self.model.generation == 2:
                self._ascii_record(now)
            case _:
                self.stats["unknown"] += 1
                send(encode_error("?"), now)

    def _level_one(self, text: str) -> None:
        s = self._settings
        letter, arg = text[0], text[1:]
        if letter == "m" and arg:
            s.multiplier = min(4, max(1, ord(arg[0])))
        elif letter == "u" and arg:
            s.usb_divider = max(1, ord(arg[0]))
        elif letter in "ed" and arg == "u":
            s.usb_enabled = letter == "e"

    def _query_value(self, letter: str) -> bytes:
        """The binary payload of ``?letter`` (upper case), or b"" for an unknown letter."""
        s = self._settings
        m = self.model
        L = letter.upper()
        if L == "G":
            return bytes((3 if self._plugged else 1,))
        if L == "S":
            return bytes((m.n_sensors,))
        if L == "N":
            return bytes((len(s.value_indices()),))
        if L == "K":
            return m.hardware_mask.to_bytes(3, "little")
        if L == "M":
            return s.mask.to_bytes(3, "little")
        if L == "P":
            return s.parameters(self._plugged)
        if L == "R":
            return bytes((1 if s.right_hand else 0,))
        if L == "T":
            return s.w1.to_bytes(2, "big") + s.w2.to_bytes(2, "big")
        if L == "V":
            return FIRMWARE_VERSION[m.generation]
        if L == "B":
            return bytes((s.baud_code,))
        if L in "FJLUDWQZY":
            return bytes((int(s.flag(L)),))
        return b""

    def info_text(self) -> str:
        """The ``?i`` text: starts with ``CG`` (BCI2000) and contains ``CyberGlove`` (Vista)."""
        m = self.model
        name = "CyberGlove III" if m.generation == 3 else "CyberGlove II"
        hand = "right" if self._settings.right_hand else "left"
        v = FIRMWARE_VERSION[m.generation]
        return (
            f"CG{m.generation} {name}, {m.n_sensors} sensors, {hand} hand, "
            f"firmware {v[0]}.{v[1]} (handeyed emulator)"
        )

    def _query(self, letter: str) -> bytes:
        if letter == "i":
            return encode_text_reply(b"?i", " \r\n" + self.info_text() + "\r\n")
        if letter.islower():
            value = self._query_value(letter)
            if not value:
                return encode_error("?")
            text = self._query_text(letter, value)
            return encode_text_reply(b"?" + letter.encode("ascii"), f"{text}\r\n")
        value = self._query_value(letter)
        return encode_reply_query(letter, value) if value else encode_error("?")

    def _query_text(self, letter: str, value: bytes) -> str:
        """The human-readable answer to a query (``?t``, ``t ?`` …): its numbers in decimal."""
        if letter == "t":
            return f" {self._settings.w1} {self._settings.w2}"
        if letter in "km":
            return f" {int.from_bytes(value, 'little')}"
        return f" {value[0]}"

    def _ascii(self, cmd: c.Ascii, now: int) -> bytes:
        """An ASCII command: echo of the text, the result if any, then CR LF NUL (§2)."""
        s = self._settings
        echo = cmd.text.encode("ascii")
        letter, args = cmd.letter, cmd.args
        try:
            if args == ("?",):
                value = self._query_value(letter)
                if not value:
                    raise ValueError(letter)
                return encode_text_reply(echo, f"{self._query_text(letter, value)}\r\n")
            nums = [int(a) for a in args]
            if letter.upper() in "FJLUDWQ" and len(nums) == 1:
                s.set_flag(letter.upper(), bool(nums[0]))
            elif letter == "t" and len(nums) == 2:
                s.w1, s.w2 = nums
            elif letter == "n" and len(nums) == 1 and 1 <= nums[0] <= 24:
                s.count = nums[0]
            elif letter == "s" and not nums:
                self._start_stream("s", now)
                return b""
            else:
                raise ValueError(letter)
        except ValueError:
            return encode_error("?", ascii=True, echo=echo)
        return encode_text_reply(echo, "\r\n")
