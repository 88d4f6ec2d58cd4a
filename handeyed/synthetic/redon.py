"""The subject takes the glove off and puts it on again: every sensor sits a little elsewhere.

Putting a CyberGlove on again moves each bend sensor over its joint; what changes is mostly
where the sensor's zero is. The manufacturer states 3° of repeatability between wearings (the
average standard deviation, calibration-literature §2, [M]), and a careful protocol's re-donning
floor is about 3.5° (Gracia-Ibáñez, §2). So a re-donned subject is the same subject with each
sensor's offset moved by a normal draw of :data:`REDON_DEG` of its own joint's angle (its gain
× that), the gains and couplings kept.
"""

from __future__ import annotations

import dataclasses
from types import MappingProxyType

import numpy as np

from handeyed.emulator.subject import Subject

#: Standard deviation of a sensor's zero between wearings, degrees of its joint.
REDON_DEG = 3.0


def redonned(
    subject: Subject, rng: np.random.Generator, *, spread_deg: float = REDON_DEG
) -> Subject:
    """``subject`` after taking the glove off and on again (see the module docstring)."""
    shifted = {}
    for name, params in subject.sensors.items():
        delta = float(rng.normal(0.0, np.radians(spread_deg))) * params.gain
        shifted[name] = dataclasses.replace(params, offset=params.offset + delta)
    return dataclasses.replace(subject, sensors=MappingProxyType(shifted))
