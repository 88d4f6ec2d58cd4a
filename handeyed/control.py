"""The control service: every request a client can make of the daemon, transport-neutral.

``await service.handle(name, payload)`` answers one request and returns its reply (a JSON-able
dict, or bytes for the calibration file); a bad payload or a request that cannot be carried
out now raises :class:`~handeyed.errors.ControlRefused` with the reason. Transports are thin
adapters over it: the Zenoh queryables (:meth:`handeyed.transport.session.ZenohSession.serve`)
today, the web console next. The names (:attr:`ControlService.names`):

* ``status``, ``calibration``, ``profiles``: what the daemon is doing, the active calibration
  file, and the profiles it can switch to (each with its fit report);
* ``reload`` (no payload), ``gain`` (``{"joint", "gain", "save"}``), ``profile`` (``{"name"}``),
  ``profile/delete`` (``{"name"}``; never the active one): only with ``[control] enabled``;
* ``calibrate/start|capture|fit|activate|cancel|redo``: calibration mode (JSON bodies, see
  :mod:`handeyed.calibration.controller`), also only with control enabled.

Payloads are JSON objects (empty means ``{}``); nothing here can name a file path.
"""

from __future__ import annotations

import asyncio
import math
from collections.abc import Awaitable, Callable
from pathlib import Path
from typing import Any, Protocol

from handeyed.config import valid_profile_name
from handeyed.errors import CalibrationError, ControlRefused
from handeyed.hand import JOINT_NAMES
from handeyed.profile.format import Profile, save_profile
from handeyed.profile.store import is_shipped
from handeyed.transport.keys import QUERIES
from handeyed.transport.payloads import PayloadError, decode

VERBS = ("reload", "gain", "profile", "profile/delete")
CALIBRATE_VERBS = ("start", "capture", "fit", "activate", "cancel", "redo")
#: The largest live gain trim accepted (paper §8 trims are a few tens of percent).
MAX_GAIN = 10.0

Reply = dict[str, Any] | bytes


class ControlTarget(Protocol):
    """What the daemon offers the control service."""

    def status(self) -> dict[str, Any]: ...

    @property
    def ready(self) -> bool:
        """False until the glove has answered and a profile is loaded (only ``status`` then)."""

    def calibration_path(self) -> Path | None:
        """The active profile's file, or None before one is loaded."""

    async def reload(self, *, reason: str, name: str | None = None) -> dict[str, Any]:
        """Load ``name`` (default the active profile) and swap it in; ``{"ok": bool, …}``."""

    def set_gain(self, joint: str, gain: float) -> None:
        """Trim ``joint``'s gain live."""

    def profiles(self) -> dict[str, Any]:
        """``{"active": NAME, "profiles": [{name, id, subject, …, joints}, …]}``."""

    def delete_profile(self, name: str) -> dict[str, Any]:
        """Remove profile ``name`` (CalibrationError when it cannot be)."""


class CalibrationMode(Protocol):
    """Calibration mode (:class:`handeyed.calibration.controller.CalibrationController`):
    one coroutine per verb of :data:`CALIBRATE_VERBS`, each taking the request's body."""

    def status(self) -> dict[str, Any]: ...

    async def start(self, body: dict[str, Any]) -> dict[str, Any]: ...

    async def capture(self, body: dict[str, Any]) -> dict[str, Any]: ...

    async def fit(self, body: dict[str, Any]) -> dict[str, Any]: ...

    async def activate(self, body: dict[str, Any]) -> dict[str, Any]: ...

    async def cancel(self, body: dict[str, Any]) -> dict[str, Any]: ...

    async def redo(self, body: dict[str, Any]) -> dict[str, Any]: ...

    async def close(self) -> None:
        """The daemon stops: end any session and release the camera."""


class ControlService:
    """Answers control requests for ``target`` (see the module docstring).

    ``calibration`` is calibration mode, when the daemon has it; ``control_enabled`` false
    serves only ``status`` and ``calibration``.
    """

    def __init__(
        self,
        target: ControlTarget,
        *,
        calibration: CalibrationMode | None = None,
        control_enabled: bool = True,
    ) -> None:
        self.target = target
        self.calibration = calibration
        self.control_enabled = control_enabled

    @property
    def names(self) -> tuple[str, ...]:
        """Every name :meth:`handle` answers."""
        if not self.control_enabled:
            return QUERIES
        return (*QUERIES, *VERBS, *(f"calibrate/{v}" for v in CALIBRATE_VERBS))

    async def handle(self, name: str, payload: bytes | str = b"") -> Reply:
        """The reply to request ``name`` with ``payload`` (JSON bytes); ControlRefused with the
        reason when it cannot be carried out."""
        if name not in self.names:
            raise ControlRefused(f"unknown request {name!r} (known: {', '.join(self.names)})")
        if name == "status":  # the queries take no payload, and ignore one
            return self.target.status()
        if not self.target.ready:
            raise ControlRefused(
                "the glove has not answered yet: "
                f"{self.target.status().get('waiting_for_glove') or 'starting'}"
            )
        if name == "calibration":
            return self._calibration_file()
        if name == "profiles":
            return self.target.profiles()
        body = _body(payload)
        if name.startswith("calibrate/"):
            return await self._calibrate(name.partition("/")[2], body)
        handler: Callable[[dict[str, Any]], Awaitable[dict[str, Any]]] = getattr(
            self, "_" + name.replace("/", "_")
        )
        return await handler(body)

    # --- requests ----------------------------------------------------------------------------

    def _calibration_file(self) -> bytes:
        path = self.target.calibration_path()
        if path is None:
            raise ControlRefused("no calibration loaded")
        try:
            return path.read_bytes()
        except OSError as err:
            raise ControlRefused(f"cannot read {path}: {err.strerror}") from err

    async def _reload(self, body: dict[str, Any]) -> dict[str, Any]:
        if body:
            raise ControlRefused("reload takes no payload")
        return _ok(await self.target.reload(reason="control/reload"))

    async def _profile(self, body: dict[str, Any]) -> dict[str, Any]:
        return _ok(await self.target.reload(reason="control/profile", name=_profile_name(body)))

    async def _profile_delete(self, body: dict[str, Any]) -> dict[str, Any]:
        try:
            return self.target.delete_profile(_profile_name(body))
        except CalibrationError as err:
            raise ControlRefused(str(err)) from None

    async def _gain(self, body: dict[str, Any]) -> dict[str, Any]:
        unknown = set(body) - {"joint", "gain", "save"}
        if unknown:
            raise ControlRefused(f"unknown field(s): {', '.join(sorted(unknown))}")
        joint, gain, save = body.get("joint"), body.get("gain"), body.get("save", False)
        if not isinstance(joint, str) or joint not in JOINT_NAMES:
            raise ControlRefused(f"'joint' must be one of the joint names, got {joint!r}")
        if (
            isinstance(gain, bool)
            or not isinstance(gain, int | float)
            or not math.isfinite(gain)
            or not 0.0 < gain <= MAX_GAIN
        ):
            raise ControlRefused(f"'gain' must be a number in (0, {MAX_GAIN:g}], got {gain!r}")
        if not isinstance(save, bool):
            raise ControlRefused("'save' must be true or false")
        self.target.set_gain(joint, float(gain))
        if save:
            path = self.target.calibration_path()
            if path is None:
                raise ControlRefused("gain applied live but not saved: no profile file")
            if is_shipped(path.parent):
                raise ControlRefused(f"gain applied live but not saved: {path.name} is a shipped "
                                     "profile, read-only (calibrate to get your own)")  # fmt: skip
            try:
                profile = Profile.load(path).with_gain(joint, float(gain))
                await asyncio.to_thread(save_profile, profile, path)
            except (CalibrationError, OSError) as err:
                raise ControlRefused(f"gain applied live but not saved: {err}") from err
        return {"ok": True, "joint": joint, "gain": float(gain), "saved": save}

    async def _calibrate(self, verb: str, body: dict[str, Any]) -> dict[str, Any]:
        if self.calibration is None:
            raise ControlRefused(
                "calibration mode is not available (it needs [control] enabled and the "
                "vision extra: pip install 'handeyed[vision]')"
            )
        result: dict[str, Any] = await getattr(self.calibration, verb)(body)
        return result


def _profile_name(body: dict[str, Any]) -> str:
    """The ``{"name": PROFILE}`` of a request; ControlRefused for anything else."""
    if set(body) != {"name"}:
        raise ControlRefused('expected {"name": PROFILE}')
    name = body["name"]
    if not isinstance(name, str) or not valid_profile_name(name):
        raise ControlRefused(f"'name' must be a profile name (no paths), got {name!r}")
    return name


def _body(payload: bytes | str) -> dict[str, Any]:
    try:
        return decode(payload)
    except PayloadError as err:
        raise ControlRefused(str(err)) from None


def _ok(result: dict[str, Any]) -> dict[str, Any]:
    """A reload result as a reply: refused with its error when it did not succeed."""
    if not result.get("ok"):
        raise ControlRefused(str(result.get("error", "refused")))
    return result
