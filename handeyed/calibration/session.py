"""Calibration session storage: an append-only directory, durable capture by capture.

Layout (DESIGN §4.5)::

    SESSION_DIR/
      session.json                       subject, glove, camera, pose list
      captures/
        0001-flat-side_radial/
          capture.json                   glove samples of the hold, time stamps, vision result
          image.png                      the camera frame (when one was taken)
      segments/                          a video session (handeyed.calibration.video)
        0001-curl-radial/
          segment.json                   the guided motion, the glove records over it, every
                                         frame's time stamp, labels (or why it was skipped)
          key-0.png …                    a few keyframe images (not all 30 a second)

A capture (or a segment) is written into a hidden ``.partial-*`` directory, every file
fsynced, then the directory is renamed to its final name and the parent fsynced. Only then is it
acknowledged, so a crash (even ``kill -9``) loses nothing already acknowledged; a partial
directory left by a crash is ignored (and removed when the session is reopened for writing).
:func:`handeyed fit <handeyed.commands.fit>` reads only this directory.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import re
import shutil
import tempfile
import uuid
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from handeyed.errors import SessionError
from handeyed.files import fsync_dir, write_atomic
from handeyed.hand import JOINT_INDEX, JOINT_NAMES
from handeyed.records import Capture, CapturePose

FORMAT = "handeyed.session"
VERSION = 1
_CAPTURE_DIR = re.compile(r"^(\d{4,})-[A-Za-z0-9_.-]+$")


@dataclass(frozen=True)
class StoredSegment:
    """One recorded segment of a video session, as read back: the ``segment`` it played (its
    JSON), the glove records (``t_ns``, ``seq``, ``sensors`` (n, S) counts), the ``frames``
    (each ``{"t_ns", "view", "angles", "confidence", "skipped", "truth"}``), the ``camera``'s
    counters and the keyframe ``images``."""

    index: int
    segment: dict[str, Any]
    t_ns: np.ndarray
    seq: np.ndarray
    sensors: np.ndarray
    frames: list[dict[str, Any]]
    camera: dict[str, Any]
    images: tuple[Path, ...]


def _safe(text: str) -> str:
    """``text`` usable in a directory name."""
    return re.sub(r"[^A-Za-z0-9_.-]", "_", text)


def _utc_now() -> str:
    return _dt.datetime.now(_dt.UTC).isoformat(timespec="seconds").replace("+00:00", "Z")


def _write_durable(path: Path, data: bytes) -> None:
    with open(path, "wb") as f:
        f.write(data)
        f.flush()
        os.fsync(f.fileno())


def _write_json_atomic(path: Path, obj: Any) -> None:
    write_atomic(path, (json.dumps(obj, indent=1) + "\n").encode())


def _check_meta(meta: dict[str, Any], meta_path: Path) -> None:
    """SessionError naming the key for a ``session.json`` whose glove or poses are malformed
    (the readers index into them)."""
    for key in ("glove", "poses"):
        if key not in meta:
            raise SessionError(f"{meta_path}: {key}: missing")
    glove = meta["glove"]
    if not isinstance(glove, dict):
        raise SessionError(f"{meta_path}: glove: expected an object")
    sensors = glove.get("sensors")
    if not isinstance(sensors, list) or not all(isinstance(s, str) for s in sensors):
        raise SessionError(f"{meta_path}: glove.sensors: expected a list of sensor names")
    poses = meta["poses"]
    if not isinstance(poses, list):
        raise SessionError(f"{meta_path}: poses: expected a list")
    for i, pose in enumerate(poses):
        if not (isinstance(pose, dict) and isinstance(pose.get("name"), str)
                and isinstance(pose.get("view"), str)
                and isinstance(pose.get("target", {}), dict)):  # fmt: skip
            raise SessionError(f"{meta_path}: poses[{i}]: expected "
                               '{"name": POSE, "view": VIEW, "target": {...}}')  # fmt: skip


class Session:
    """A calibration session directory, for reading or appending.

    ``Session.create(dir, …)`` starts one; ``Session.open(dir)`` opens an existing one (to read
    it, or to resume and append more captures).
    """

    def __init__(self, directory: Path, meta: dict[str, Any]) -> None:
        self.directory = directory
        self.meta = meta

    # --- creating and opening ----------------------------------------------------------------

    @classmethod
    def create(
        cls,
        directory: str | os.PathLike[str],
        *,
        subject: str,
        glove: Mapping[str, Any],
        camera: Mapping[str, Any],
        poses: Sequence[CapturePose],
        hand_length_mm: float = 185.0,
        video: Mapping[str, Any] | None = None,
    ) -> Session:
        path = Path(directory)
        if (path / "session.json").exists():
            raise SessionError(f"{path}: a session already exists here (open it to resume)")
        (path / "captures").mkdir(parents=True, exist_ok=True)
        meta = {
            "format": FORMAT,
            "version": VERSION,
            "id": uuid.uuid4().hex[:12],
            "created": _utc_now(),
            "subject": subject,
            "glove": dict(glove),
            "camera": dict(camera),
            "hand_length_mm": float(hand_length_mm),
            "poses": [p.to_json() for p in poses],
        }
        if video is not None:  # a video session: its script and budget
            meta["mode"] = "video"
            meta["video"] = dict(video)
        _write_json_atomic(path / "session.json", meta)
        return cls(path, meta)

    @classmethod
    def open(cls, directory: str | os.PathLike[str], *, for_writing: bool = False) -> Session:
        path = Path(directory)
        meta_path = path / "session.json"
        try:
            meta = json.loads(meta_path.read_text())
        except FileNotFoundError:
            raise SessionError(f"{meta_path}: no such file (not a calibration session)") from None
        except (OSError, json.JSONDecodeError, UnicodeDecodeError) as err:
            raise SessionError(f"{meta_path}: unreadable: {err}") from err
        except RecursionError:  # json recurses once per nesting level
            raise SessionError(f"{meta_path}: unreadable: nested too deeply") from None
        if not isinstance(meta, dict) or meta.get("format") != FORMAT:
            raise SessionError(f"{meta_path}: format: expected {FORMAT!r}")
        if meta.get("version") != VERSION:
            raise SessionError(
                f"{meta_path}: version: expected {VERSION}, got {meta.get('version')!r}"
            )
        _check_meta(meta, meta_path)
        session = cls(path, meta)
        if for_writing:
            session.remove_partials()
            if session.segments_dir.is_dir():
                for p in session.segments_dir.iterdir():
                    if p.name.startswith(".partial-"):
                        shutil.rmtree(p, ignore_errors=True)
        return session

    # --- properties --------------------------------------------------------------------------

    @property
    def poses(self) -> list[CapturePose]:
        return [CapturePose.from_json(p) for p in self.meta["poses"]]

    @property
    def sensors(self) -> tuple[str, ...]:
        return tuple(self.meta["glove"]["sensors"])

    @property
    def captures_dir(self) -> Path:
        return self.directory / "captures"

    def capture_dirs(self) -> list[Path]:
        if not self.captures_dir.is_dir():
            return []
        found = [
            p for p in self.captures_dir.iterdir() if p.is_dir() and _CAPTURE_DIR.match(p.name)
        ]
        return sorted(found, key=lambda p: int(_CAPTURE_DIR.match(p.name).group(1)))  # type: ignore[union-attr]

    def remove_partials(self) -> list[Path]:
        """Remove what a crash left mid-write (never acknowledged); return what was removed."""
        removed = []
        if self.captures_dir.is_dir():
            for p in self.captures_dir.iterdir():
                if p.name.startswith(".partial-"):
                    shutil.rmtree(p, ignore_errors=True)
                    removed.append(p)
        return removed

    def next_index(self) -> int:
        dirs = self.capture_dirs()
        return 1 + max((int(_CAPTURE_DIR.match(p.name).group(1)) for p in dirs), default=0)  # type: ignore[union-attr]

    def captured_poses(self) -> set[str]:
        """Names of the poses that have at least one usable capture (for resuming)."""
        return {c.pose for c in self.captures() if c.usable}

    # --- writing -----------------------------------------------------------------------------

    def add_capture(
        self,
        *,
        pose: str,
        view: str,
        t_ns: Sequence[int],
        seq: Sequence[int],
        sensors: np.ndarray,
        frame_t_ns: int | None,
        vision: Mapping[str, Any],
        png: bytes | None = None,
        truth: Mapping[str, float] | None = None,
        usable: bool = True,
    ) -> Path:
        """Store one capture durably and return its directory. Returns only once it is on disk.

        ``vision`` is the vision result as JSON (``angles``, ``confidence``, ``unmeasured`` …);
        ``usable`` false keeps a capture whose vision measured too little (its pose is retaken).
        """
        sensors = np.asarray(sensors)
        if sensors.ndim != 2 or sensors.shape[1] != len(self.sensors) or len(sensors) == 0:
            raise SessionError(
                f"capture sensors must be (n, {len(self.sensors)}), got shape {sensors.shape}"
            )
        if not (len(t_ns) == len(seq) == len(sensors)):
            raise SessionError("capture t_ns, seq and sensors must have the same length")
        index = self.next_index()
        name = f"{index:04d}-{_safe(pose)}-{_safe(view)}"
        partial = Path(tempfile.mkdtemp(dir=self.captures_dir, prefix=".partial-"))
        try:
            record = {
                "index": index,
                "pose": pose,
                "view": view,
                "frame_t_ns": frame_t_ns,
                "samples": {
                    "t_ns": [int(t) for t in t_ns],
                    "seq": [int(s) for s in seq],
                    "sensors": sensors.astype(int).tolist(),
                },
                "vision": dict(vision),
                "image": "image.png" if png is not None else None,
                "usable": bool(usable),
            }
            if truth is not None:
                record["truth"] = {k: float(v) for k, v in truth.items()}
            if png is not None:
                _write_durable(partial / "image.png", png)
            _write_durable(partial / "capture.json", (json.dumps(record) + "\n").encode())
            fsync_dir(partial)
            final = self.captures_dir / name
            os.rename(partial, final)
        except BaseException:
            shutil.rmtree(partial, ignore_errors=True)
            raise
        fsync_dir(self.captures_dir)
        return final

    # --- video segments ----------------------------------------------------------------------

    @property
    def segments_dir(self) -> Path:
        return self.directory / "segments"

    @property
    def is_video(self) -> bool:
        """True for a video session (``session.json`` ``mode``)."""
        return self.meta.get("mode") == "video"

    def segment_dirs(self) -> list[Path]:
        if not self.segments_dir.is_dir():
            return []
        found = [p for p in self.segments_dir.iterdir()
                 if p.is_dir() and _CAPTURE_DIR.match(p.name)]  # fmt: skip
        return sorted(found, key=lambda p: int(_CAPTURE_DIR.match(p.name).group(1)))  # type: ignore[union-attr]

    def add_segment(
        self,
        *,
        segment: Mapping[str, Any],
        t_ns: Sequence[int],
        seq: Sequence[int],
        sensors: np.ndarray,
        frames: Sequence[Mapping[str, Any]],
        camera: Mapping[str, Any],
        keyframes: Sequence[bytes] = (),
    ) -> Path:
        """Store one recorded segment durably (as :meth:`add_capture`: a partial directory,
        fsynced, renamed) and return its directory."""
        sensors = np.asarray(sensors)
        if sensors.ndim != 2 or sensors.shape[1] != len(self.sensors):
            raise SessionError(
                f"segment sensors must be (n, {len(self.sensors)}), got shape {sensors.shape}"
            )
        if not (len(t_ns) == len(seq) == len(sensors)):
            raise SessionError("segment t_ns, seq and sensors must have the same length")
        self.segments_dir.mkdir(exist_ok=True)
        dirs = self.segment_dirs()
        index = 1 + max((int(_CAPTURE_DIR.match(p.name).group(1)) for p in dirs), default=0)  # type: ignore[union-attr]
        name = f"{index:04d}-{_safe(str(segment.get('name', 'segment')))}"
        partial = Path(tempfile.mkdtemp(dir=self.segments_dir, prefix=".partial-"))
        try:
            images = [f"key-{i}.png" for i in range(len(keyframes))]
            record = {
                "index": index,
                "segment": dict(segment),
                "samples": {"t_ns": [int(t) for t in t_ns], "seq": [int(q) for q in seq],
                            "sensors": sensors.astype(int).tolist()},
                "frames": [dict(f) for f in frames],
                "camera": dict(camera),
                "images": images,
            }  # fmt: skip
            for image, png in zip(images, keyframes, strict=True):
                _write_durable(partial / image, png)
            _write_durable(partial / "segment.json", (json.dumps(record) + "\n").encode())
            fsync_dir(partial)
            os.rename(partial, self.segments_dir / name)
        except BaseException:
            shutil.rmtree(partial, ignore_errors=True)
            raise
        fsync_dir(self.segments_dir)
        return self.segments_dir / name

    def segments(self) -> list[StoredSegment]:
        """The recorded segments, in order; SessionError naming the file for a damaged one."""
        return [self._read_segment(d) for d in self.segment_dirs()]

    def _read_segment(self, d: Path) -> StoredSegment:
        path = d / "segment.json"
        try:
            rec = json.loads(path.read_text())
            samples = rec["samples"]
            sensors = np.asarray(samples["sensors"], dtype=float).reshape(-1, len(self.sensors))
            t_ns = np.asarray(samples["t_ns"], dtype=np.int64)
            seq = np.asarray(samples["seq"], dtype=np.int64)
            if not (len(t_ns) == len(seq) == len(sensors)):
                raise SessionError(f"{path}: samples: t_ns, seq and sensors differ in length")
            frames = rec["frames"]
            if not isinstance(frames, list) or not all(isinstance(f, dict) for f in frames):
                raise SessionError(f"{path}: frames: expected a list of objects")
            for i, f in enumerate(frames):
                if not isinstance(f.get("t_ns"), int):
                    raise SessionError(f"{path}: frames[{i}].t_ns: expected an integer (ns)")
            segment = rec["segment"]
            if not isinstance(segment, dict):
                raise SessionError(f"{path}: segment: expected an object")
            return StoredSegment(
                index=int(rec["index"]), segment=segment, t_ns=t_ns, seq=seq, sensors=sensors,
                frames=frames, camera=dict(rec.get("camera") or {}),
                images=tuple(d / str(name) for name in rec.get("images") or ()),
            )  # fmt: skip
        except SessionError:
            raise
        except (OSError, ValueError, KeyError, TypeError, AttributeError, OverflowError) as err:
            raise SessionError(f"{path}: unreadable segment: {err}") from err
        except RecursionError:
            raise SessionError(f"{path}: unreadable segment: nested too deeply") from None

    # --- reading -----------------------------------------------------------------------------

    def captures(self) -> list[Capture]:
        return list(self.iter_captures())

    def iter_captures(self) -> Iterator[Capture]:
        for d in self.capture_dirs():
            yield self._read_capture(d)

    def _read_capture(self, d: Path) -> Capture:
        path = d / "capture.json"
        try:
            rec = json.loads(path.read_text())
            samples = rec["samples"]
            vision = rec.get("vision") or {}
            sensors = np.asarray(samples["sensors"], dtype=float)
            if sensors.ndim != 2 or sensors.shape[1] != len(self.sensors):
                raise SessionError(f"{path}: samples.sensors: expected (n, {len(self.sensors)})")
            angles = {
                k: float(v) for k, v in (vision.get("angles") or {}).items() if k in JOINT_INDEX
            }
            confidence = {k: float(v) for k, v in (vision.get("confidence") or {}).items()}
            truth = rec.get("truth")
            return Capture(
                index=int(rec["index"]),
                pose=str(rec["pose"]),
                view=str(rec["view"]),
                t_ns=tuple(int(t) for t in samples["t_ns"]),
                seq=tuple(int(s) for s in samples["seq"]),
                sensors=sensors,
                frame_t_ns=rec.get("frame_t_ns"),
                angles=angles,
                confidence=confidence,
                unmeasured=dict(vision.get("unmeasured") or {}),
                vision=vision,
                truth={k: float(v) for k, v in truth.items()} if truth else None,
                image=(d / rec["image"]) if rec.get("image") else None,
                usable=bool(rec.get("usable", True)),
            )
        except SessionError:
            raise
        except (OSError, ValueError, KeyError, TypeError, AttributeError, OverflowError) as err:
            raise SessionError(f"{path}: unreadable capture: {err}") from err
        except RecursionError:  # json recurses once per nesting level
            raise SessionError(f"{path}: unreadable capture: nested too deeply") from None

    def label_arrays(self, *, use_truth: bool = False) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(counts (n, S), angles (n, 25), confidence (n, 25))`` over all captures.

        Angles are the vision labels (or the synthetic truth with ``use_truth``, for the oracle);
        NaN where a capture's view did not measure a joint.
        """
        caps = self.captures()
        n = len(caps)
        counts = np.zeros((n, len(self.sensors)))
        angles = np.full((n, len(JOINT_NAMES)), np.nan)
        conf = np.zeros((n, len(JOINT_NAMES)))
        for i, cap in enumerate(caps):
            counts[i] = cap.counts
            source = cap.truth if use_truth else cap.angles
            if source is None:
                continue
            for joint, value in source.items():
                j = JOINT_INDEX.get(joint)
                if j is None:
                    continue
                angles[i, j] = value
                conf[i, j] = 1.0 if use_truth else cap.confidence.get(joint, 1.0)
        return counts, angles, conf
