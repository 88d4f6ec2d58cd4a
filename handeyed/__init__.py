"""handeyed: CyberGlove bend sensors to calibrated hand joint angles, streamed over Zenoh.

The public API is what this module exports; everything else is internal.
"""

from handeyed.errors import (
    CalibrationError,
    ConfigError,
    ControlRefused,
    DeviceError,
    DeviceInitError,
    DeviceIOError,
    DeviceReportedError,
    DeviceTimeout,
    DeviceUnsupported,
    FrameError,
    HandeyedError,
    ProtocolUsageError,
    SessionError,
    SubjectError,
    TransportError,
    VisionError,
)
from handeyed.gloves import GLOVE_MODELS
from handeyed.hand import JOINT_NAMES, POSTURE_JOINTS, SENSORS_18, SENSORS_22
from handeyed.records import JointSample, LinkState, RawRecord

__version__ = "0.1.0"

__all__ = [
    "CalibrationError",
    "ConfigError",
    "ControlRefused",
    "DeviceError",
    "DeviceIOError",
    "DeviceInitError",
    "DeviceReportedError",
    "DeviceTimeout",
    "DeviceUnsupported",
    "FrameError",
    "GLOVE_MODELS",
    "HandeyedError",
    "JOINT_NAMES",
    "JointSample",
    "LinkState",
    "POSTURE_JOINTS",
    "ProtocolUsageError",
    "RawRecord",
    "SENSORS_18",
    "SENSORS_22",
    "SessionError",
    "SubjectError",
    "TransportError",
    "VisionError",
    "__version__",
]
