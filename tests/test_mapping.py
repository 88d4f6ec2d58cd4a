"""The vectorised Mapper against a plain per-joint reference loop."""

from __future__ import annotations

import numpy as np
import pytest

from handeyed.errors import CalibrationError
from handeyed.hand import (
    DIP_OF_PIP,
    JOINT_BY_NAME,
    JOINT_NAMES,
    SENSORS_18,
    SENSORS_22,
    JointGroup,
)
from handeyed.profile import Mapper, Profile, expand_features, feature_count


def random_profile(rng: np.random.Generator, sensors: tuple[str, ...], bits: int = 8) -> Profile:
    """A profile mixing every model, with some joints absent, on random sensors."""
    joints: dict[str, dict] = {}
    scale = 1.0 / (255 if bits == 8 else 4094)
    for name in JOINT_NAMES:
        is_dip = JOINT_BY_NAME[name].group is JointGroup.DIP
        choices = ["linear", "linear2", "ridge", "poly", "absent"] + (
            ["ratio"] * 2 if is_dip else []
        )
        model = str(rng.choice(choices))
        if model == "absent":
            continue
        if model == "ratio":
            joints[name] = {
                "model": "ratio",
                "sensors": [],
                "features": "linear",
                "intercept": 0,
                "coef": [],
                "gain": float(rng.uniform(0.5, 1.5)),
            }
            continue
        n = {"linear": 1, "linear2": 2}.get(model, int(rng.integers(1, 6)))
        chosen = [str(s) for s in rng.choice(sensors, size=n, replace=False)]
        features = "quadratic" if model == "poly" else "linear"
        n_coef = feature_count(features, n)
        coef = rng.normal(0, scale, n_coef)
        coef[n:] *= scale  # quadratic terms: radians per count²
        joints[name] = {
            "model": model,
            "sensors": chosen,
            "features": features,
            "intercept": float(rng.normal(0, 1)),
            "coef": coef.tolist(),
            "gain": float(rng.uniform(0.5, 1.5)),
        }
    data = {
        "format": "handeyed.calibration",
        "version": 1,
        "id": f"random-{rng.integers(1 << 30)}",
        "created": "2024-05-01T12:00:00Z",
        "subject": "random",
        "glove": {"model": "test", "sensors": list(sensors), "hand": "right", "bits": bits},
        "joints": joints,
        "dip_ratio": {
            f: float(rng.uniform(0.5, 0.8)) for f in ("index", "middle", "ring", "pinky")
        },
    }
    return Profile.from_dict(data, "random.json")


def reference_angles(profile: Profile, live: tuple[str, ...], counts: np.ndarray) -> np.ndarray:
    """The file format's definition, joint by joint (DIP rows after their PIP rows)."""
    by_name = dict(zip(live, np.asarray(counts, float), strict=True))
    out = np.zeros(len(JOINT_NAMES))
    for i, name in enumerate(JOINT_NAMES):
        jmap = profile.joint_map(name)
        if jmap is None or jmap.model == "ratio":
            continue
        x = np.array([by_name[s] for s in jmap.sensors])
        phi = expand_features(jmap.features, x)
        out[i] = jmap.gain * (jmap.intercept + float(np.dot(jmap.coef, phi)))
    for i, name in enumerate(JOINT_NAMES):
        jmap = profile.joint_map(name)
        if jmap is not None and jmap.model == "ratio":
            finger = JOINT_BY_NAME[name].finger
            pip = out[JOINT_NAMES.index(DIP_OF_PIP[name])]
            out[i] = jmap.gain * profile.dip_ratio[finger] * pip
    return out


@pytest.mark.parametrize("seed", range(40))
def test_mapper_matches_reference_loop(seed: int) -> None:
    rng = np.random.default_rng(seed)
    sensors = SENSORS_18 if seed % 3 == 0 else SENSORS_22
    bits = 12 if seed % 4 == 1 else 8
    top = 255 if bits == 8 else 4094
    profile = random_profile(rng, sensors, bits)
    # the live glove may send the sensors in another order, and more of them
    live = tuple(str(s) for s in rng.permutation(SENSORS_22 if seed % 2 else sensors))
    mapper = Mapper.from_profile(profile, live, bits=bits)
    counts = rng.integers(1, top + 1, size=(20, len(live)))
    batch = mapper.map_batch(counts)
    out = np.full(len(JOINT_NAMES), np.nan)
    for k, record in enumerate(counts):
        want = reference_angles(profile, live, record)
        np.testing.assert_allclose(mapper.map(record), want, rtol=0, atol=1e-12)
        # a tuple of ints (RawRecord.sensors) and an `out` buffer give the same numbers
        got = mapper.map(tuple(int(c) for c in record), out=out)
        assert got is out
        np.testing.assert_allclose(out, want, rtol=0, atol=1e-12)
        np.testing.assert_allclose(batch[k], want, rtol=0, atol=1e-12)
    assert batch.shape == (20, 25)
    missing = [JOINT_NAMES.index(n) for n in profile.missing]
    assert np.all(batch[:, missing] == 0.0)


def test_products_shared_between_joints_are_computed_once() -> None:
    rng = np.random.default_rng(3)
    base = random_profile(rng, SENSORS_22).to_dict()
    poly = {
        "model": "poly",
        "sensors": ["index_mcp", "middle_mcp"],
        "intercept": 0.0,
        "coef": [0.001, 0.002, 1e-6, 2e-6, 3e-6],
    }
    base["joints"] = {
        "index_abd": poly,
        "middle_abd": {**poly, "sensors": ["middle_mcp", "index_mcp"]},
    }
    profile = Profile.from_dict(base)
    mapper = Mapper.from_profile(profile, SENSORS_22)
    assert mapper.n_features == 1 + 22 + 3  # the constant, every sensor, aa ab bb
    counts = rng.integers(1, 256, size=22)
    np.testing.assert_allclose(
        mapper.map(counts), reference_angles(profile, SENSORS_22, counts), rtol=0, atol=1e-12
    )


def test_set_gain_changes_one_row_and_the_dip_that_follows() -> None:
    rng = np.random.default_rng(11)
    data = random_profile(rng, SENSORS_18).to_dict()
    data["joints"]["index_pip"] = {
        "model": "linear",
        "sensors": ["index_pip"],
        "intercept": -0.5,
        "coef": [0.01],
    }
    data["joints"]["index_dip"] = {"model": "ratio", "sensors": [], "intercept": 0, "coef": []}
    profile = Profile.from_dict(data)
    mapper = Mapper.from_profile(profile, SENSORS_18)
    counts = rng.integers(1, 256, size=(5, 18))
    before = mapper.map_batch(counts)

    mapper.set_gain("index_pip", 2.0)
    assert mapper.gains["index_pip"] == 2.0
    after = mapper.map_batch(counts)
    pip, dip = JOINT_NAMES.index("index_pip"), JOINT_NAMES.index("index_dip")
    np.testing.assert_allclose(after[:, pip], 2.0 * before[:, pip], atol=1e-12)
    np.testing.assert_allclose(after[:, dip], 2.0 * before[:, dip], atol=1e-12)
    others = [i for i in range(25) if i not in (pip, dip)]
    np.testing.assert_array_equal(after[:, others], before[:, others])

    mapper.set_gain("index_dip", 0.5)
    trimmed = profile.with_gain("index_pip", 2.0).with_gain("index_dip", 0.5)
    for record in counts:
        np.testing.assert_allclose(
            mapper.map(record), reference_angles(trimmed, SENSORS_18, record), atol=1e-12
        )
    # the same trims on a fresh mapper built from the trimmed profile
    fresh = Mapper.from_profile(trimmed, SENSORS_18)
    np.testing.assert_allclose(fresh.map_batch(counts), mapper.map_batch(counts), atol=1e-12)


def test_set_gain_rejects_bad_input() -> None:
    mapper = Mapper.from_profile(random_profile(np.random.default_rng(0), SENSORS_22), SENSORS_22)
    with pytest.raises(CalibrationError, match="unknown joint 'elbow'"):
        mapper.set_gain("elbow", 1.0)
    with pytest.raises(CalibrationError, match="finite"):
        mapper.set_gain("index_mcp", float("nan"))
    with pytest.raises(CalibrationError, match="finite"):
        mapper.set_gain("index_mcp", True)


def test_profile_sensors_must_be_on_the_live_glove() -> None:
    profile = random_profile(np.random.default_rng(5), SENSORS_22)
    with pytest.raises(CalibrationError) as info:
        Mapper.from_profile(profile, SENSORS_18)
    message = str(info.value)
    assert message.startswith(f"{profile.id}: glove.sensors: ")
    assert "index_dip, middle_dip, ring_dip, pinky_dip" in message
    # an 18-sensor profile runs on a 22-sensor glove
    small = random_profile(np.random.default_rng(5), SENSORS_18)
    Mapper.from_profile(small, SENSORS_22)


def test_bits_mismatch_is_refused() -> None:
    profile = random_profile(np.random.default_rng(2), SENSORS_22, bits=8)
    with pytest.raises(
        CalibrationError,
        match=r"glove\.bits: profile expects 8-bit counts, live glove sends 12-bit",
    ):
        Mapper.from_profile(profile, SENSORS_22, bits=12)


def test_record_length_must_match() -> None:
    mapper = Mapper.from_profile(random_profile(np.random.default_rng(1), SENSORS_18), SENSORS_18)
    with pytest.raises(ValueError, match="record has 22 sensors, mapper expects 18"):
        mapper.map(np.ones(22))
    with pytest.raises(ValueError, match=r"shape \(n, 18\)"):
        mapper.map_batch(np.ones((3, 22)))


def test_absent_joints_are_zero_and_absent_dip_follows_pip() -> None:
    data = random_profile(np.random.default_rng(9), SENSORS_18).to_dict()
    data["joints"] = {
        "ring_pip": {"model": "linear", "sensors": ["ring_pip"], "intercept": 0.1, "coef": [0.004]}
    }
    data["dip_ratio"] = {"ring": 0.6}
    profile = Profile.from_dict(data)
    mapper = Mapper.from_profile(profile, SENSORS_18)
    angles = mapper.map(np.full(18, 100))
    ring_pip = 0.1 + 0.4
    assert angles[JOINT_NAMES.index("ring_pip")] == pytest.approx(ring_pip)
    assert angles[JOINT_NAMES.index("ring_dip")] == pytest.approx(0.6 * ring_pip)
    assert set(mapper.missing) == set(JOINT_NAMES) - {"ring_pip"} - set(DIP_OF_PIP)
    assert np.count_nonzero(angles) == 2
