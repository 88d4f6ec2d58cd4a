"""The daemon's configuration: one typed object, validated once.

Sources, highest precedence first: command line (applied by the caller through
:func:`apply_overrides`), ``HANDEYED_<SECTION>_<KEY>`` environment variables, the TOML file, the
defaults below. Every key is optional. Unknown keys, wrong types and out-of-range values raise
:class:`~handeyed.errors.ConfigError` naming the source and the dotted key; only the CLI turns
that into exit code 2.
"""

from __future__ import annotations

import dataclasses
import ipaddress
import json
import os
import re
import tomllib
import typing
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Any

from handeyed.errors import ConfigError
from handeyed.gloves import AUTO, BAUD_RATES, INTERFACES, MODEL_NAMES, MODES, NOMINAL_RATE_HZ

GLOVE_MODELS = (AUTO, *MODEL_NAMES)
GLOVE_MODES = MODES
ZENOH_MODES = ("peer", "client", "router")
_PROFILE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")
_ENDPOINT = re.compile(r"^(tcp|udp|tls|quic|ws|unixsock-stream)/.+$")
_NAMESPACE = re.compile(r"^[A-Za-z0-9_-]+(/[A-Za-z0-9_-]+)*$")
_OUTPUT_NAME = re.compile(r"^[A-Za-z][A-Za-z0-9_-]{0,31}$")
#: Keys every ``[outputs.NAME]`` table may have besides the sink's own.
_OUTPUT_KEYS = ("enabled", "sink", "queue")
#: Output names the daemon uses for its own sinks (calibration mode's and the console's taps).
RESERVED_OUTPUTS = ("calibration", "console")


@dataclass(frozen=True, slots=True)
class GloveConfig:
    """``[glove]``: the glove link. ``rate_hz`` is records per second (poll or stream rate).

    ``interface`` is how the glove is reached (:data:`handeyed.gloves.INTERFACES`): ``serial``
    (``port`` is the device), ``replay`` (``port`` is a recording played back as a glove) or
    ``virtual`` (the emulated glove in-process, with ``run --emulate``).
    """

    interface: str = "serial"
    port: str = "/dev/ttyUSB0"
    model: str = "auto"
    baud: int = 115200
    rate_hz: float = NOMINAL_RATE_HZ
    mode: str = "poll"
    reply_timeout_s: float = 0.5


@dataclass(frozen=True, slots=True)
class CalibrationConfig:
    """``[calibration]``: profiles are ``<profile_dir>/<active>.json``.

    An empty ``profile_dir`` means ``<state>/profiles`` and an empty ``session_dir``
    ``<state>/sessions``, the state directory being ``$STATE_DIRECTORY`` under systemd or
    ``~/.local/state/handeyed`` (:mod:`handeyed.paths`); with a ``profile_dir`` set, sessions
    default to ``<profile_dir>/sessions``. ``generic`` falls back to the shipped profile.
    """

    profile_dir: str = ""
    active: str = "generic"
    watch: bool = True
    session_dir: str = ""


@dataclass(frozen=True, slots=True)
class FilterConfig:
    """``[filter]``: the constant-velocity Kalman smoother per joint.

    ``process_noise`` is the white-noise acceleration spectral density (rad²/s³);
    ``measurement_noise`` the variance of one mapped angle (rad²).
    """

    enabled: bool = True
    process_noise: float = 50.0
    measurement_noise: float = 1e-4


@dataclass(frozen=True, slots=True)
class ZenohConfig:
    """``[zenoh]``: the session. ``glove`` names the key segment (default: the glove's hand)."""

    mode: str = "peer"
    listen: tuple[str, ...] = ("tcp/127.0.0.1:7447",)
    connect: tuple[str, ...] = ()
    namespace: str = "handeyed"
    config_file: str = ""
    glove: str = ""
    #: Opt-in for control queryables on non-loopback endpoints without access control/auth.
    allow_remote_control: bool = False


@dataclass(frozen=True, slots=True)
class ControlConfig:
    """``[control]``: the ``control/*`` queryables (reload, gain, profile)."""

    enabled: bool = True


@dataclass(frozen=True, slots=True)
class ConsoleConfig:
    """``[console]``: the web console the daemon serves (:mod:`handeyed.console`).

    ``listen`` is ``HOST:PORT`` (loopback by default); on any other address a ``token`` is
    required, which every request then carries (``Authorization: Bearer TOKEN``).
    """

    enabled: bool = True
    listen: str = "127.0.0.1:8470"
    token: str = ""


@dataclass(frozen=True, slots=True)
class CameraConfig:
    """``[camera]``: the calibration camera.

    ``source`` is the device (an index ``"0"`` or ``/dev/video0``), a URL, a video file, an
    image or image folder, or ``synthetic``. ``width``/``height`` (px) and ``fps`` ask the
    device for a mode (0: its default); ``exposure`` fixes the exposure in the driver's units
    (V4L2: 100 µs; 0: automatic). ``intrinsics`` is the file ``handeyed camera calibrate``
    wrote (empty: a nominal webcam); ``distance_mm`` how far the camera is from the back of
    the hand (0: 1.6 hand lengths).
    """

    source: str = "synthetic"
    width: int = 0
    height: int = 0
    fps: float = 0.0
    exposure: float = 0.0
    intrinsics: str = ""
    distance_mm: float = 0.0


@dataclass(frozen=True, slots=True)
class OutputConfig:
    """One ``[outputs.NAME]`` table: a sink (:mod:`handeyed.sinks`).

    ``enabled`` (default true for a table that is there), ``sink`` the class when it is not a
    built-in one (``"module:Class"``), ``queue`` how many records a blocking sink may fall
    behind before the newest are dropped (0: the default), ``options`` the table's other keys,
    which the sink's own ``Options`` checks when the daemon is built.
    """

    name: str
    enabled: bool = True
    sink: str = ""
    queue: int = 0
    options: Mapping[str, Any] = field(default_factory=lambda: MappingProxyType({}))


#: The outputs of a configuration that names none: the Zenoh JSON streams and the OpenXR poses.
DEFAULT_OUTPUTS = (OutputConfig("zenoh"), OutputConfig("pose"))


@dataclass(frozen=True, slots=True)
class Config:
    glove: GloveConfig = field(default_factory=GloveConfig)
    calibration: CalibrationConfig = field(default_factory=CalibrationConfig)
    filter: FilterConfig = field(default_factory=FilterConfig)
    zenoh: ZenohConfig = field(default_factory=ZenohConfig)
    control: ControlConfig = field(default_factory=ControlConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)
    console: ConsoleConfig = field(default_factory=ConsoleConfig)
    outputs: tuple[OutputConfig, ...] = DEFAULT_OUTPUTS
    #: Where the file came from (for messages), or None for pure defaults.
    source: str | None = None
    #: Where each key that is not a default was set: dotted key → the file's path,
    #: ``"environment"`` or ``"command line"`` (the last one that set it).
    origins: Mapping[str, str] = field(default_factory=lambda: MappingProxyType({}))

    def origin(self, key: str) -> str:
        """Where the dotted ``key`` got its value (``"default"`` when nothing set it)."""
        return self.origins.get(key, "default")


_SECTION_TYPES = {
    "glove": GloveConfig,
    "calibration": CalibrationConfig,
    "filter": FilterConfig,
    "zenoh": ZenohConfig,
    "control": ControlConfig,
    "camera": CameraConfig,
    "console": ConsoleConfig,
}


def _field_types(cls: type) -> dict[str, Any]:
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls)}


def _coerce(value: Any, hint: Any, *, source: str, key: str) -> Any:
    """Check ``value`` against the annotation ``hint``; TOML gives ints for floats, allow that."""
    if hint is bool:
        if isinstance(value, bool):
            return value
        raise ConfigError(f"expected true or false, got {value!r}", source=source, key=key)
    if hint is int:
        if isinstance(value, int) and not isinstance(value, bool):
            return value
        raise ConfigError(f"expected an integer, got {value!r}", source=source, key=key)
    if hint is float:
        if isinstance(value, int | float) and not isinstance(value, bool):
            return float(value)
        raise ConfigError(f"expected a number, got {value!r}", source=source, key=key)
    if hint is str:
        if isinstance(value, str):
            return value
        raise ConfigError(f"expected a string, got {value!r}", source=source, key=key)
    origin = typing.get_origin(hint)
    if origin is tuple:
        if not isinstance(value, list | tuple) or not all(isinstance(v, str) for v in value):
            raise ConfigError(f"expected a list of strings, got {value!r}", source=source, key=key)
        return tuple(value)
    if origin in (dict, Mapping):  # a table of strings: name = "value"
        if not isinstance(value, Mapping):
            raise ConfigError(f"expected a table of strings, got {value!r}", source=source, key=key)
        for name, item in value.items():
            if not isinstance(item, str):
                raise ConfigError(f"expected a string, got {item!r}", source=source,
                                  key=f"{key}.{name}")  # fmt: skip
        return MappingProxyType(dict(value))
    raise ConfigError(f"unsupported type {hint}", source=source, key=key)  # pragma: no cover


def parse_table(cls: type, table: Mapping[str, Any], *, source: str, key: str) -> Any:
    """A ``cls`` (a dataclass of typed fields) from a config table; ConfigError names
    ``key.field`` for an unknown key or a wrong type."""
    hints = _field_types(cls)
    values = {}
    for name, value in table.items():
        dotted = f"{key}.{name}"
        if name not in hints:
            known = ", ".join(hints) or "none"
            raise ConfigError(f"unknown key (known: {known})", source=source, key=dotted)
        values[name] = _coerce(value, hints[name], source=source, key=dotted)
    return cls(**values)


def _outputs(
    value: Any, base: tuple[OutputConfig, ...], *, source: str
) -> tuple[OutputConfig, ...]:
    """``[outputs.NAME]`` tables over ``base`` (a table replaces the output of its name)."""
    if not isinstance(value, Mapping):
        raise ConfigError("expected a table of [outputs.NAME] tables", source=source, key="outputs")
    merged = {o.name: o for o in base}
    for name, table in value.items():
        key = f"outputs.{name}"
        if not _OUTPUT_NAME.match(name):
            raise ConfigError("not an output name (letters, digits, _ -)", source=source, key=key)
        if name in RESERVED_OUTPUTS:
            raise ConfigError("the daemon's own output has this name; choose another",
                              source=source, key=key)  # fmt: skip
        if not isinstance(table, Mapping):
            raise ConfigError("expected a table", source=source, key=key)
        options = {k: v for k, v in table.items() if k not in _OUTPUT_KEYS}
        previous = merged.get(name)
        enabled = _coerce(table.get("enabled", True), bool, source=source, key=f"{key}.enabled")
        sink = _coerce(table.get("sink", ""), str, source=source, key=f"{key}.sink")
        queue = _coerce(table.get("queue", 0), int, source=source, key=f"{key}.queue")
        if not 0 <= queue <= 1_000_000:
            raise ConfigError(f"must be 0..1000000 records, got {queue}", source=source,
                              key=f"{key}.queue")  # fmt: skip
        if previous is not None and set(table) <= {"enabled"}:
            # only switched on or off: keep its settings
            options, sink, queue = dict(previous.options), previous.sink, previous.queue
        merged[name] = OutputConfig(name, enabled, sink, queue, MappingProxyType(options))
    return tuple(merged.values())


def _build(data: Mapping[str, Any], *, source: str, base: Config | None = None) -> Config:
    base = base or Config()
    sections: dict[str, Any] = {}
    for name, value in data.items():
        if name == "outputs":
            sections[name] = _outputs(value, base.outputs, source=source)
            continue
        if name not in _SECTION_TYPES:
            known = ", ".join([*_SECTION_TYPES, "outputs"])
            raise ConfigError(f"unknown section (known: {known})", source=source, key=name)
        if not isinstance(value, Mapping):
            raise ConfigError("expected a table", source=source, key=name)
        cls = _SECTION_TYPES[name]
        hints = _field_types(cls)
        current = getattr(base, name)
        updates = {}
        for key, v in value.items():
            dotted = f"{name}.{key}"
            if key not in hints:
                known = ", ".join(hints)
                raise ConfigError(f"unknown key (known: {known})", source=source, key=dotted)
            updates[key] = _coerce(v, hints[key], source=source, key=dotted)
        sections[name] = dataclasses.replace(current, **updates)
    origins = dict(base.origins)
    for name, value in data.items():
        if isinstance(value, Mapping):
            origins.update({f"{name}.{key}": source for key in value})
    return dataclasses.replace(base, **sections, origins=MappingProxyType(origins))


def validate(config: Config, *, source: str) -> Config:
    """Range and consistency checks; raise ConfigError naming the key."""

    def fail(key: str, reason: str) -> typing.NoReturn:
        raise ConfigError(reason, source=source, key=key)

    g = config.glove
    if g.interface not in INTERFACES:
        fail("glove.interface", f"must be one of {', '.join(INTERFACES)}, got {g.interface!r}")
    if g.model not in GLOVE_MODELS:
        fail("glove.model", f"must be one of {', '.join(GLOVE_MODELS)}, got {g.model!r}")
    if g.mode not in GLOVE_MODES:
        fail("glove.mode", f"must be one of {', '.join(GLOVE_MODES)}, got {g.mode!r}")
    if g.baud not in BAUD_RATES:
        fail("glove.baud", f"must be one of {', '.join(map(str, BAUD_RATES))}, got {g.baud}")
    if not 0.1 <= g.rate_hz <= 200.0:
        fail("glove.rate_hz", f"must be between 0.1 and 200 records/s, got {g.rate_hz}")
    if not 0.01 <= g.reply_timeout_s <= 30.0:
        fail("glove.reply_timeout_s", f"must be between 0.01 and 30 s, got {g.reply_timeout_s}")
    if not g.port:
        fail("glove.port", "must not be empty (use --emulate for the emulated glove)")
    c = config.calibration
    for key, directory in (("calibration.profile_dir", c.profile_dir),
                           ("calibration.session_dir", c.session_dir)):  # fmt: skip
        if directory and _expanded(directory) is None:
            fail(key, f"{directory!r} starts with ~USER, and there is no such user")
    if not _PROFILE_NAME.match(c.active):
        fail("calibration.active", f"not a profile name (letters, digits, _ . -): {c.active!r}")
    f = config.filter
    if not f.process_noise > 0:
        fail("filter.process_noise", f"must be > 0, got {f.process_noise}")
    if not f.measurement_noise > 0:
        fail("filter.measurement_noise", f"must be > 0, got {f.measurement_noise}")
    z = config.zenoh
    if z.mode not in ZENOH_MODES:
        fail("zenoh.mode", f"must be one of {', '.join(ZENOH_MODES)}, got {z.mode!r}")
    for key, endpoints in (("zenoh.listen", z.listen), ("zenoh.connect", z.connect)):
        for ep in endpoints:
            if not _ENDPOINT.match(ep):
                fail(key, f"not a Zenoh endpoint like tcp/127.0.0.1:7447: {ep!r}")
    if z.mode == "client" and not z.connect and not z.config_file:
        fail("zenoh.connect", "client mode needs at least one endpoint to connect to")
    if not _NAMESPACE.match(z.namespace):
        fail("zenoh.namespace", f"not a key expression prefix: {z.namespace!r}")
    if z.glove and not _NAMESPACE.match(z.glove):
        fail("zenoh.glove", f"not a key expression segment: {z.glove!r}")
    if z.config_file and not _is_file(Path(z.config_file)):
        fail("zenoh.config_file", f"no such file: {z.config_file!r}")
    _validate_camera(config.camera, fail)
    _validate_console(config.console, fail)
    return config


def _expanded(text: str) -> Path | None:
    """``text`` as a path with ``~`` expanded; None when ``~USER`` names no user."""
    try:
        return Path(text).expanduser()
    except RuntimeError:
        return None


def _is_file(path: Path | None) -> bool:
    """``path.is_file()``, False too when the name cannot be looked up (too long, …)."""
    try:
        return path is not None and path.is_file()
    except OSError:
        return False


def split_listen(listen: str) -> tuple[str, int]:
    """``HOST:PORT`` (``[::1]:PORT`` for IPv6) as its host and port; ValueError if it is not."""
    host, sep, port = listen.rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"expected HOST:PORT, got {listen!r}")
    return host.removeprefix("[").removesuffix("]"), int(port)


def is_loopback_host(host: str) -> bool:
    """True when ``host`` (a name or an address) only reaches this machine."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def _validate_console(console: ConsoleConfig, fail: Callable[[str, str], typing.NoReturn]) -> None:
    if not console.enabled:
        return
    try:
        host, _ = split_listen(console.listen)
    except ValueError as err:
        fail("console.listen", str(err))
    if console.token and (len(console.token) < 16 or not console.token.isprintable()):
        fail("console.token", "a token must be at least 16 printable characters")
    if not is_loopback_host(host) and not console.token:
        fail(
            "console.token",
            f"the console listens on {console.listen}, which other machines "
            "reach: set a token (or listen on 127.0.0.1)",
        )


def _validate_camera(cam: CameraConfig, fail: Callable[[str, str], typing.NoReturn]) -> None:
    if not cam.source:
        fail("camera.source", "must not be empty (a device index, /dev/videoN, URL, file, "
                              "folder or 'synthetic')")  # fmt: skip
    if (cam.width == 0) != (cam.height == 0):
        fail("camera.width", "set width and height together (or neither)")
    for key, px in (("camera.width", cam.width), ("camera.height", cam.height)):
        if px != 0 and not 16 <= px <= 8192:
            fail(key, f"must be 16..8192 px, or 0 for the camera's default, got {px}")
    if cam.fps != 0 and not 1.0 <= cam.fps <= 240.0:
        fail("camera.fps", f"must be 1..240 frames/s, or 0 for the camera's default, got {cam.fps}")
    if cam.exposure < 0:
        fail("camera.exposure", f"must be >= 0 (0: automatic), got {cam.exposure}")
    if cam.distance_mm != 0 and not 100.0 <= cam.distance_mm <= 3000.0:
        fail("camera.distance_mm", f"must be 100..3000 mm, or 0 for 1.6 hand lengths, "
                                   f"got {cam.distance_mm}")  # fmt: skip
    if cam.intrinsics and not _is_file(_expanded(cam.intrinsics)):
        fail("camera.intrinsics", f"no such file: {cam.intrinsics!r} (write one with "
                                  "'handeyed camera calibrate')")  # fmt: skip


def load(
    path: str | os.PathLike[str] | None, *, environ: Mapping[str, str] | None = None
) -> Config:
    """Defaults, then the TOML file at ``path`` (if any), then ``HANDEYED_*`` variables.

    The result is not yet range-checked: apply command-line overrides, then :func:`validate`.
    """
    config = Config()
    if path is not None:
        source = str(path)
        try:
            text = Path(path).read_text(encoding="utf-8")
        except FileNotFoundError:
            raise ConfigError("no such file", source=source) from None
        except OSError as err:
            raise ConfigError(f"cannot read: {err.strerror}", source=source) from err
        except UnicodeDecodeError as err:
            raise ConfigError(f"not UTF-8 text: {err}", source=source) from err
        try:
            data = tomllib.loads(text)
        except tomllib.TOMLDecodeError as err:
            raise ConfigError(f"not valid TOML: {err}", source=source) from err
        except RecursionError:  # tomllib recurses once per nesting level
            raise ConfigError("not valid TOML: arrays or tables nested too deeply",
                              source=source) from None  # fmt: skip
        config = dataclasses.replace(_build(data, source=source), source=source)
    return from_environment(config, os.environ if environ is None else environ)


def _env_value(raw: str, hint: Any) -> Any:
    if hint is bool:
        lowered = raw.strip().lower()
        if lowered in ("1", "true", "yes", "on"):
            return True
        if lowered in ("0", "false", "no", "off"):
            return False
        return raw
    if hint is int:
        try:
            return int(raw)
        except ValueError:
            return raw
    if hint is float:
        try:
            return float(raw)
        except ValueError:
            return raw
    if typing.get_origin(hint) is tuple:
        text = raw.strip()
        if text.startswith("["):
            try:
                return json.loads(text)
            except json.JSONDecodeError:
                return raw
        return [p.strip() for p in text.split(",") if p.strip()]
    return raw


def from_environment(config: Config, environ: Mapping[str, str]) -> Config:
    """Apply ``HANDEYED_<SECTION>_<KEY>`` variables (e.g. ``HANDEYED_GLOVE_PORT``).

    Lists are comma-separated or JSON; booleans 1/0, true/false, yes/no, on/off.
    """
    data: dict[str, dict[str, Any]] = {}
    for section, cls in _SECTION_TYPES.items():
        for key, hint in _field_types(cls).items():
            var = f"HANDEYED_{section}_{key}".upper()
            if var in environ:
                data.setdefault(section, {})[key] = _env_value(environ[var], hint)
    for output in config.outputs:  # HANDEYED_OUTPUTS_<NAME>_ENABLED switches an output
        var = f"HANDEYED_OUTPUTS_{output.name}_ENABLED".upper().replace("-", "_")
        if var in environ:
            value = _env_value(environ[var], bool)
            data.setdefault("outputs", {})[output.name] = {"enabled": value}
    if not data:
        return config
    return _build(data, source="environment", base=config)


def apply_overrides(config: Config, overrides: Mapping[str, Any]) -> Config:
    """Apply command-line values by dotted key (``{"glove.port": "/dev/pts/3"}``)."""
    data: dict[str, dict[str, Any]] = {}
    for dotted, value in overrides.items():
        section, _, key = dotted.partition(".")
        data.setdefault(section, {})[key] = value
    return _build(data, source="command line", base=config) if data else config


def is_loopback_endpoint(endpoint: str) -> bool:
    """True when a Zenoh endpoint only reaches this machine (127.0.0.0/8, ::1, localhost, unix)."""
    proto, _, rest = endpoint.partition("/")
    if proto.startswith("unixsock"):
        return True
    host = rest.split("#", 1)[0]
    host = host[1 : host.find("]")] if host.startswith("[") else host.rsplit(":", 1)[0]
    return is_loopback_host(host)


def valid_profile_name(name: str) -> bool:
    """Profile names are file stems, never paths."""
    return bool(_PROFILE_NAME.match(name)) and ".." not in name
