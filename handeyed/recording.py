"""Recordings of the daemon's streams: a writer (a sink) and a reader (an iterable).

Two formats, chosen by the file's extension (:mod:`handeyed.recording_formats`): JSON Lines,
here, and MCAP (``.mcap``, :mod:`handeyed.recording_mcap`), which carries more channels.

A recording is JSON Lines. The first line is a header, every other line one message as it was
received::

    {"format": "handeyed.recording", "version": 1, "created": "...", "source": "...", "keys": [...]}
    {"stream": "raw", "rx_ns": 1702..., "msg": {"seq": 1, "t_ns": ..., "sensors": [...], ...}}
    {"stream": "joints", "rx_ns": 1702..., "msg": {"seq": 1, ..., "angles": {...}}}

``rx_ns`` is the recorder's wall clock (ns) at reception; replay keeps the recorded spacing
of ``rx_ns``. JSON Lines is append-friendly: a recorder killed mid-write loses at most its last
line, and :class:`RecordingReader` reports such a torn tail instead of failing the whole file.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

from handeyed.errors import SessionError

FORMAT = "handeyed.recording"
VERSION = 1
STREAMS = ("raw", "joints")


class RecordingError(SessionError):
    """A recording file is malformed."""


@dataclass(frozen=True, slots=True)
class RecordedMessage:
    """One recorded message: which stream, when it arrived (ns, wall clock), the payload."""

    stream: str
    rx_ns: int
    msg: dict[str, Any]


class RecordingWriter:
    """Appends messages to a recording; flushes each line so a crash loses at most one."""

    def __init__(self, path: str | os.PathLike[str], *, source: str, keys: list[str]) -> None:
        self.path = Path(path)
        self._file: IO[str] = open(self.path, "w", encoding="utf-8")  # noqa: SIM115
        header = {
            "format": FORMAT,
            "version": VERSION,
            "created": _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds"),
            "source": source,
            "keys": keys,
        }
        self._file.write(json.dumps(header) + "\n")
        self.count = 0

    def write(self, stream: str, msg: dict[str, Any], rx_ns: int | None = None) -> None:
        self.write_payload(stream, json.dumps(msg, separators=(",", ":")), rx_ns)

    def write_payload(self, stream: str, payload: bytes | str, rx_ns: int | None = None) -> None:
        """Write a message that is already a JSON object's text (a stream payload as the
        daemon encodes it), without parsing and encoding it again."""
        if stream not in STREAMS:
            raise ValueError(f"unknown stream {stream!r}")
        text = payload.decode() if isinstance(payload, bytes) else payload
        rx = time.time_ns() if rx_ns is None else rx_ns
        self._file.write(f'{{"stream":"{stream}","rx_ns":{rx},"msg":{text}}}\n')
        self._file.flush()
        self.count += 1

    def write_sample(self, sample: Any, payload: bytes | str, rx_ns: int | None = None) -> None:
        """A joint sample's ``joints`` payload (what :mod:`handeyed.recording_mcap` also writes
        as a JointState, with the sample's rates)."""
        self.write_payload("joints", payload, rx_ns)

    def close(self) -> None:
        if not self._file.closed:
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()

    def __enter__(self) -> RecordingWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class RecordingReader:
    """Iterates the messages of a recording, in file order.

    ``header`` is the first line. A torn last line (a recorder killed mid-write) is skipped and
    counted in ``torn``; any other malformed line raises :class:`RecordingError` naming the line.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self.torn = 0
        try:
            with open(self.path, encoding="utf-8") as f:
                first = f.readline()
        except FileNotFoundError:
            raise RecordingError(f"{self.path}: no such file") from None
        except (OSError, UnicodeDecodeError) as err:
            raise RecordingError(f"{self.path}: unreadable: {err}") from err
        try:
            header = json.loads(first)
        except json.JSONDecodeError:
            header = None
        if not isinstance(header, dict) or header.get("format") != FORMAT:
            raise RecordingError(f"{self.path}:1: not a handeyed recording (format {FORMAT!r})")
        if header.get("version") != VERSION:
            raise RecordingError(
                f"{self.path}:1: version: expected {VERSION}, got {header.get('version')!r}"
            )
        self.header = header

    def __iter__(self) -> Iterator[RecordedMessage]:
        with open(self.path, encoding="utf-8") as f:
            lines = f.readlines()
        last = len(lines)
        for number, line in enumerate(lines[1:], start=2):
            try:
                rec = json.loads(line)
                stream, rx_ns, msg = rec["stream"], int(rec["rx_ns"]), rec["msg"]
                if stream not in STREAMS or not isinstance(msg, dict):
                    raise ValueError(f"bad stream or message: {stream!r}")
            except (json.JSONDecodeError, KeyError, TypeError, ValueError) as err:
                if number == last and not line.endswith("\n"):
                    self.torn += 1
                    return
                raise RecordingError(f"{self.path}:{number}: malformed line: {err}") from err
            yield RecordedMessage(stream, rx_ns, msg)
