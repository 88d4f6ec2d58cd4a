"""The per-record pipeline: mapping, smoothing and the two payloads."""

import json
import math

import numpy as np
import pytest

from handeyed.filtering import JointKalman
from handeyed.hand import JOINT_NAMES, SENSORS_22
from handeyed.pipeline import Pipeline
from handeyed.profile.mapper import Mapper
from handeyed.profile.store import ProfileStore
from handeyed.records import RawRecord


@pytest.fixture
def generic():
    return ProfileStore(None, "cg2-22").load("generic")[0]


def test_payloads_follow_the_schema_and_round_trip_floats(generic):
    pipe = Pipeline(Mapper.from_profile(generic, SENSORS_22), JointKalman(25, 0.01, 50.0, 1e-4), "left")
    rng = np.random.default_rng(0)
    for seq in range(200):
        rec = RawRecord(seq=seq, t_ns=1_700_000_000_000_000_000 + seq, sensors=tuple(rng.integers(1, 256, 22).tolist()),
                        device_ticks=seq * 1152, status=0x85)
        joints, raw = pipe.process(rec)
        j = json.loads(joints)
        assert list(j) == ["seq", "t_ns", "glove", "calibration", "filtered", "angles"]
        assert j["seq"] == seq and j["glove"] == "left" and j["filtered"] is True
        assert j["calibration"] == generic.id
        # Every float survives the text form exactly.
        assert [j["angles"][n] for n in JOINT_NAMES] == pipe.last_angles.tolist()
        r = json.loads(raw)
        assert r == {"seq": seq, "t_ns": rec.t_ns, "glove": "left", "sensors": list(rec.sensors),
                     "device_ticks": seq * 1152, "status": 0x85}


def test_non_finite_angles_become_null_and_unfiltered_says_so(generic):
    pipe = Pipeline(Mapper.from_profile(generic, SENSORS_22), None, "right")
    rec = RawRecord(seq=1, t_ns=2, sensors=(100,) * 22)
    angles = pipe.map(rec).copy()
    angles[3] = math.nan
    angles[4] = math.inf
    j = json.loads(pipe.encode_joints(rec, angles))
    assert j["filtered"] is False
    assert j["angles"][JOINT_NAMES[3]] is None and j["angles"][JOINT_NAMES[4]] is None


def test_swapping_the_mapper_changes_the_next_record(generic):
    pipe = Pipeline(Mapper.from_profile(generic, SENSORS_22), None, "right")
    rec = RawRecord(seq=1, t_ns=2, sensors=(120,) * 22)
    before = json.loads(pipe.process(rec)[0])
    trimmed = Mapper.from_profile(generic.with_gain("index_mcp", 2.0), SENSORS_22)
    pipe.mapper = trimmed
    after = json.loads(pipe.process(rec)[0])
    assert after["angles"]["index_mcp"] == pytest.approx(2 * before["angles"]["index_mcp"])
