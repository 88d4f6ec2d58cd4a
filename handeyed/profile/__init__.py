"""Calibration profiles: the per-user map from raw sensor counts to joint angles.

Below calibration (it never imports the fitter): the file format and its validation
(:mod:`.format`), the vectorised per-record mapper (:mod:`.mapper`) and the profile directory
(:mod:`.store`). The hot path reads profiles through this package only; fitting produces a
:class:`Profile`.
"""

from handeyed.profile.format import (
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
from handeyed.profile.mapper import Mapper
from handeyed.profile.store import ProfileStore, load_generic_profile, shipped_dir

__all__ = [
    "FEATURES",
    "FORMAT",
    "MODELS",
    "VERSION",
    "JointMap",
    "Mapper",
    "Profile",
    "ProfileStore",
    "expand_features",
    "feature_count",
    "load_generic_profile",
    "ratio_joint",
    "save_profile",
    "shipped_dir",
]
