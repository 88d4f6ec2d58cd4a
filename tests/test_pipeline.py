"""The per-record pipeline (mapping, smoothing → a JointSample) and the two JSON payloads."""

import json
import math

import numpy as np
import pytest

from handeyed.filtering import JointKalman
from handeyed.hand import JOINT_NAMES, SENSORS_22
from handeyed.pipeline import Pipeline
from handeyed.profile.mapper import Mapper
from handeyed.profile.store import ProfileStore
from handeyed.records import JointSample, RawRecord
from handeyed.transport.payloads import JointsEncoder, encode_raw


@pytest.fixture
def generic():
    return ProfileStore(None, "cg2-22").load("generic")[0]


def test_payloads_follow_the_schema_and_round_trip_floats(generic):
    pipe = Pipeline(Mapper.from_profile(generic, SENSORS_22), JointKalman(25, 0.01, 50.0, 1e-4), "left")
    encoder = JointsEncoder("left")
    rng = np.random.default_rng(0)
    for seq in range(200):
        rec = RawRecord(seq=seq, t_ns=1_700_000_000_000_000_000 + seq, sensors=tuple(rng.integers(1, 256, 22).tolist()),
                        device_ticks=seq * 1152, status=0x85)
        sample = pipe.process(rec)
        assert isinstance(sample, JointSample) and (sample.seq, sample.t_ns) == (seq, rec.t_ns)
        j = json.loads(encoder.encode(sample))
        assert list(j) == ["seq", "t_ns", "glove", "calibration", "filtered", "angles", "clamped"]
        assert j["clamped"] == list(sample.clamped)
        assert j["seq"] == seq and j["glove"] == "left" and j["filtered"] is True
        assert j["calibration"] == generic.id
        # Every float survives the text form exactly.
        assert [j["angles"][n] for n in JOINT_NAMES] == sample.angles.tolist()
        r = json.loads(encode_raw(rec, "left"))
        assert r == {"seq": seq, "t_ns": rec.t_ns, "glove": "left", "sensors": list(rec.sensors),
                     "device_ticks": seq * 1152, "status": 0x85}


def test_non_finite_angles_become_null_and_unfiltered_says_so(generic):
    pipe = Pipeline(Mapper.from_profile(generic, SENSORS_22), None, "right")
    rec = RawRecord(seq=1, t_ns=2, sensors=(100,) * 22)
    sample = pipe.process(rec)
    sample.angles[3] = math.nan
    sample.angles[4] = math.inf
    j = json.loads(JointsEncoder("right").encode(sample))
    assert j["filtered"] is False
    assert j["angles"][JOINT_NAMES[3]] is None and j["angles"][JOINT_NAMES[4]] is None
    assert j["invalid"] == [JOINT_NAMES[3], JOINT_NAMES[4]]  # the reason for each null


def test_swapping_the_mapper_changes_the_next_record(generic):
    pipe = Pipeline(Mapper.from_profile(generic, SENSORS_22), None, "right")
    rec = RawRecord(seq=1, t_ns=2, sensors=(120,) * 22)
    before = pipe.process(rec).as_dict()
    trimmed = Mapper.from_profile(generic.with_gain("index_mcp", 2.0), SENSORS_22)
    pipe.mapper = trimmed
    after = pipe.process(rec)
    assert after.as_dict()["index_mcp"] == pytest.approx(2 * before["index_mcp"])
    assert after.calibration == trimmed.profile_id


def test_each_sample_owns_its_angles(generic):
    """Sinks on other threads keep samples: the next record must not overwrite them."""
    pipe = Pipeline(Mapper.from_profile(generic, SENSORS_22), JointKalman(25, 0.01, 50.0, 1e-4), "right")
    first = pipe.process(RawRecord(seq=0, t_ns=0, sensors=(60,) * 22))
    kept = first.angles.copy()
    pipe.process(RawRecord(seq=1, t_ns=1, sensors=(200,) * 22))
    assert first.angles is not kept and np.array_equal(first.angles, kept)


def test_angles_stay_in_the_range_of_motion_and_say_when_they_were_clamped(generic):
    from handeyed.hand import JOINT_LOWER, JOINT_UPPER

    pipe = Pipeline(Mapper.from_profile(generic, SENSORS_22), None, "right")
    raw = pipe.mapper.map_batch(np.array([[1] * 22, [255] * 22, [128] * 22]))
    for counts, unclamped in zip(([1] * 22, [255] * 22, [128] * 22), raw, strict=True):
        sample = pipe.process(RawRecord(seq=0, t_ns=0, sensors=tuple(counts)))
        outside = [n for n, v, lo, hi in zip(JOINT_NAMES, unclamped, JOINT_LOWER, JOINT_UPPER, strict=True)
                   if not lo <= v <= hi]
        assert list(sample.clamped) == outside
        assert np.all(sample.angles >= JOINT_LOWER) and np.all(sample.angles <= JOINT_UPPER)
        assert np.allclose(sample.angles, np.clip(unclamped, JOINT_LOWER, JOINT_UPPER))
