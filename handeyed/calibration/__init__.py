"""Calibration: per-user profiles (sensor counts → joint angles) and the vectorised mapper.

The public surface is :class:`Profile` (a validated calibration file, DESIGN §4.4),
:func:`save_profile` (atomic write) and :class:`Mapper` (the per-record hot path).
"""

from handeyed.calibration.mapping import Mapper
from handeyed.calibration.profile import (
    FEATURES,
    FORMAT,
    MODELS,
    VERSION,
    JointMap,
    Profile,
    expand_features,
    feature_count,
    ratio_joint,
    save_profile,
)

__all__ = [
    "FEATURES",
    "FORMAT",
    "MODELS",
    "VERSION",
    "JointMap",
    "Mapper",
    "Profile",
    "expand_features",
    "feature_count",
    "ratio_joint",
    "save_profile",
]
