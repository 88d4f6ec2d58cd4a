"""Where handeyed keeps what it writes when the configuration does not say: its state directory.

Fitted profiles, the remembered active profile and calibration sessions go to

* ``$STATE_DIRECTORY`` when systemd runs the daemon with ``StateDirectory=`` (the shipped
  units: ``/var/lib/handeyed``),
* else ``$XDG_STATE_HOME/handeyed`` (``~/.local/state/handeyed`` when that is unset),

as ``profiles/`` and ``sessions/`` below it. A ``[calibration] profile_dir`` or ``session_dir``
in the configuration replaces them. The profiles shipped with handeyed stay the fallback for
``generic`` (:mod:`handeyed.profile.store`).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path

from handeyed.config import CalibrationConfig


def state_dir(environ: Mapping[str, str] | None = None) -> Path:
    """The state directory (see the module docstring); not created here."""
    env = os.environ if environ is None else environ
    systemd = env.get("STATE_DIRECTORY", "")
    if systemd:
        # systemd lists one path per StateDirectory= entry, ':'-separated; the first is ours.
        return Path(systemd.split(":", 1)[0])
    xdg = env.get("XDG_STATE_HOME", "")
    base = Path(xdg) if xdg and Path(xdg).is_absolute() else Path.home() / ".local" / "state"
    return base / "handeyed"


def profile_dir(cal: CalibrationConfig, environ: Mapping[str, str] | None = None) -> Path:
    """``[calibration] profile_dir``, or ``<state>/profiles``."""
    if cal.profile_dir:
        return Path(cal.profile_dir).expanduser()
    return state_dir(environ) / "profiles"


def session_dir(cal: CalibrationConfig, environ: Mapping[str, str] | None = None) -> Path:
    """``[calibration] session_dir``, or ``<profile_dir>/sessions`` when the profile directory
    is configured, or ``<state>/sessions``."""
    if cal.session_dir:
        return Path(cal.session_dir).expanduser()
    if cal.profile_dir:
        return profile_dir(cal, environ) / "sessions"
    return state_dir(environ) / "sessions"
