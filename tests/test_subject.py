"""The synthetic subject: files, validation, and the sensor response model."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from handeyed.cli import main as cli_main
from handeyed.emulator.subject import (
    DEAD_SENSOR_PROBABILITY,
    HIGH_RES_SCALE,
    NOMINAL,
    Subject,
)
from handeyed.errors import SubjectError
from handeyed.gloves import glove_model
from handeyed.hand import JOINT_INDEX, JOINT_LOWER, JOINT_NAMES, JOINT_UPPER, SENSORS_22
from handeyed.poses import named_pose, random_poses

CG22 = glove_model("cg2-22")
CG18 = glove_model("cg2-18")
CG3 = glove_model("cg3")

MINIMAL = """
[subject]
name = "alice"
hand = "right"
seed = 7
hand_length_mm = 185
[anatomy]
dip_ratio = { index = 0.62, middle = 0.70, ring = 0.66, pinky = 0.58 }
[sensors]
noise_counts = 0.8
dead = []
[sensors.index_mcp]
offset = 48
gain = 105.0
curvature = -9.0
coupling = { middle_mcp = 6.0 }
"""


def _angles(**deg: float) -> np.ndarray:
    a = np.zeros(len(JOINT_NAMES))
    for name, value in deg.items():
        a[JOINT_INDEX[name]] = math.radians(value)
    return a


# --- files ------------------------------------------------------------------------------------


def test_the_documented_example_loads_with_defaults_for_the_rest():
    s = Subject.from_toml(MINIMAL)
    assert (s.name, s.hand, s.seed, s.hand_length_mm) == ("alice", "right", 7, 185.0)
    assert s.dip_ratio["middle"] == 0.70
    p = s.sensors["index_mcp"]
    assert (p.offset, p.gain, p.curvature) == (48, 105.0, -9.0)
    assert dict(p.coupling) == {"middle_mcp": 6.0}
    # a sensor without a table gets the average subject's response
    assert s.sensors["ring_pip"] == Subject.default().sensors["ring_pip"]
    assert s.noise_counts == 0.8


#: The first random subjects with a dead sensor, and with a stuck one (found, not hard-coded).
DEAD_SEEDS = [k for k in range(400) if Subject.random(k).dead and not Subject.random(k).stuck][:2]
STUCK_SEEDS = [k for k in range(400) if Subject.random(k).stuck][:2]


@pytest.mark.parametrize("seed", [0, 1, *DEAD_SEEDS, *STUCK_SEEDS])
def test_random_subjects_round_trip_through_toml(seed):
    s = Subject.random(seed)
    again = Subject.from_toml(s.to_toml())
    assert again == s
    assert again.to_toml() == s.to_toml()


def test_random_subjects_include_dead_and_stuck_sensors():
    assert len(DEAD_SEEDS) == 2 and len(STUCK_SEEDS) == 2


@settings(max_examples=25, deadline=None)
@given(st.integers(min_value=0, max_value=2**31), st.sampled_from(["right", "left"]))
def test_any_random_subject_round_trips(seed, hand):
    s = Subject.random(seed, hand=hand, name='n"quoted\\')
    assert Subject.from_toml(s.to_toml()) == s


def test_default_round_trips_and_has_no_dead_sensor():
    d = Subject.default()
    assert Subject.from_toml(d.to_toml()) == d
    assert d.dead == () and not d.stuck


def test_load_reads_a_file(tmp_path):
    path = tmp_path / "bob.toml"
    path.write_text(Subject.random(3, name="bob").to_toml())
    assert Subject.load(path) == Subject.random(3, name="bob")


def test_random_is_deterministic_and_seeds_differ():
    assert Subject.random(5) == Subject.random(5)
    assert Subject.random(5).sensors != Subject.random(6).sensors


def test_missing_file_names_the_file(tmp_path):
    path = tmp_path / "nobody.toml"
    with pytest.raises(SubjectError) as info:
        Subject.load(path)
    assert str(path) in str(info.value)


def test_malformed_toml_names_the_file_and_line(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text("[subject]\nname = \"x\nhand = 'right'\n")
    with pytest.raises(SubjectError) as info:
        Subject.load(path)
    assert info.value.source == str(path)
    assert str(path) in str(info.value) and "line 2" in str(info.value)


BAD = [
    ("[subjects]\nname = 'x'\n", "subjects"),
    ("[subject]\nnmae = 'x'\n", "subject.nmae"),
    ("[subject]\nhand = 'middle'\n", "subject.hand"),
    ("[subject]\nhand = 3\n", "subject.hand"),
    ("[subject]\nname = 5\n", "subject.name"),
    ("[subject]\nseed = 1.5\n", "subject.seed"),
    ("[subject]\nseed = -1\n", "subject.seed"),
    ("[subject]\nhand_length_mm = '185'\n", "subject.hand_length_mm"),
    ("[subject]\nhand_length_mm = 5\n", "subject.hand_length_mm"),
    ("subject = 3\n", "subject"),
    ("[anatomy]\ndip_ratio = { thumb = 0.6 }\n", "anatomy.dip_ratio.thumb"),
    ("[anatomy]\ndip_ratio = 0.6\n", "anatomy.dip_ratio"),
    ("[anatomy]\ndip_ratio = { ring = 3.0 }\n", "anatomy.dip_ratio.ring"),
    ("[anatomy]\nratio = 1\n", "anatomy.ratio"),
    ("[sensors]\nnoise_counts = 'loud'\n", "sensors.noise_counts"),
    ("[sensors]\nnoise_counts = -1\n", "sensors.noise_counts"),
    ("[sensors]\nnoise_counts = true\n", "sensors.noise_counts"),
    ("[sensors]\ndead = 'index_mcp'\n", "sensors.dead"),
    ("[sensors]\ndead = ['index_mcp', 'index_knuckle']\n", "sensors.dead[1]"),
    ("[sensors]\nstuck = { wrist_roll = 3 }\n", "sensors.stuck.wrist_roll"),
    ("[sensors]\nstuck = { wrist_yaw = 300 }\n", "sensors.stuck.wrist_yaw"),
    ("[sensors.index_knuckle]\ngain = 3\n", "sensors.index_knuckle"),
    ("[sensors.index_mcp]\ngain = 'x'\n", "sensors.index_mcp.gain"),
    ("[sensors.index_mcp]\ngian = 3\n", "sensors.index_mcp.gian"),
    ("[sensors.index_mcp]\noffset = 300\n", "sensors.index_mcp.offset"),
    ("[sensors.index_mcp]\noffset = nan\n", "sensors.index_mcp.offset"),
    ("[sensors.index_mcp]\ncurvature = [1]\n", "sensors.index_mcp.curvature"),
    ("[sensors.index_mcp]\ncoupling = 3\n", "sensors.index_mcp.coupling"),
    ("[sensors.index_mcp]\ncoupling = { middle_knuckle = 3 }\n",
     "sensors.index_mcp.coupling.middle_knuckle"),
    ("[sensors.index_mcp]\ncoupling = { middle_mcp = 'a' }\n",
     "sensors.index_mcp.coupling.middle_mcp"),
    ("[sensors]\nindex_mcp = 3\n", "sensors.index_mcp"),
]  # fmt: skip


@pytest.mark.parametrize(("text", "key"), BAD, ids=[k for _, k in BAD])
def test_every_validation_error_names_the_file_and_key(tmp_path, text, key):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(SubjectError) as info:
        Subject.load(path)
    err = info.value
    assert err.source == str(path)
    assert err.key == key
    assert str(err).startswith(f"{path}: {key}: ")


# --- the response -----------------------------------------------------------------------------


def test_response_follows_the_documented_formula():
    s = Subject.from_toml(MINIMAL)
    a = _angles(index_mcp=40.0, middle_mcp=30.0)
    u = math.radians(40.0)
    expected = 48 + 105.0 * u - 9.0 * u * u + 6.0 * math.radians(30.0)
    got = s.sensor_response(a, CG22)[CG22.sensors.index("index_mcp")]
    assert got == pytest.approx(expected, abs=1e-9)
    hr = s.sensor_response(a, CG3, high_res=True)[CG3.sensors.index("index_mcp")]
    assert hr == pytest.approx(expected * HIGH_RES_SCALE, abs=1e-9)


def test_abduction_sensor_measures_the_spread_between_two_fingers():
    s = Subject.default()
    i = CG22.sensors.index("index_middle_abd")
    together = s.sensor_response(_angles(index_abd=10.0, middle_abd=10.0), CG22)[i]
    rest = s.sensor_response(_angles(), CG22)[i]
    spread = s.sensor_response(_angles(index_abd=15.0), CG22)[i]
    assert together == pytest.approx(rest)  # both fingers moved together: no spread
    assert spread < rest - 30  # fingers apart: the gap sensor straightens, fewer counts


def test_counts_are_quantised_and_clipped_8_bit_and_12_bit():
    rng = np.random.default_rng(1)
    s = Subject.random(2)
    poses = rng.uniform(JOINT_LOWER - 0.5, JOINT_UPPER + 0.5, (4000, len(JOINT_NAMES)))
    for model, top, high_res in ((CG22, 255, False), (CG18, 255, False), (CG3, 4094, True)):
        c = s.sensor_counts(poses, model, rng, high_res=high_res)
        assert c.dtype == np.int64 and c.shape == (4000, model.n_sensors)
        assert c.min() == 1 and c.max() == top  # far past the range, clipping is reached
        r = s.sensor_response(poses, model, high_res=high_res)
        inside = (r > 5) & (r < top - 5)
        # inside the range, a count is the rounded response plus noise of a few counts
        params = [s.sensors[n] for n in model.sensors]
        if high_res:
            std = max(p.noise_high_res or s.noise_counts_high_res for p in params)
        else:
            std = s.noise_counts * max(p.noise_scale for p in params)
        assert np.abs(c - r)[inside].max() < 0.5 + 6 * std


def test_18_sensor_glove_reads_the_same_sensors_without_the_dips():
    s = Subject.random(4)
    a = random_poses(np.random.default_rng(0), 50)
    full = s.sensor_response(a, CG22)
    short = s.sensor_response(a, CG18)
    cols = [CG22.sensors.index(name) for name in CG18.sensors]
    np.testing.assert_array_equal(short, full[:, cols])


def test_batch_equals_one_pose_at_a_time():
    s = Subject.random(9)
    a = random_poses(np.random.default_rng(3), 20)
    batch = s.sensor_response(a, CG22)
    for k in range(20):
        np.testing.assert_allclose(batch[k], s.sensor_response(a[k], CG22), rtol=0, atol=1e-12)


def test_rejects_wrong_shapes():
    with pytest.raises(ValueError, match="25"):
        Subject.default().sensor_response(np.zeros(23), CG22)


@pytest.mark.parametrize(
    ("high_res", "attr"), [(False, "noise_counts"), (True, "noise_counts_high_res")]
)
def test_noise_std_matches_the_file(high_res, attr):
    text = MINIMAL.replace("noise_counts = 0.8", "noise_counts = 0.8\nnoise_counts_high_res = 1.3")
    s = Subject.from_toml(text)
    pose = named_pose("pinch")
    n = 20000
    poses = np.tile(pose, (n, 1))
    model = CG3 if high_res else CG22
    c = s.sensor_counts(poses, model, np.random.default_rng(11), high_res=high_res)
    r = s.sensor_response(pose, model, high_res=high_res)
    # rounding adds 1/12 count² of variance (Sheppard); take it out, then compare
    var = ((c - r) ** 2).mean(axis=0) - 1.0 / 12.0
    std = np.sqrt(np.clip(var, 0.0, None))
    assert np.median(std) == pytest.approx(getattr(s, attr), rel=0.05)


def test_without_rng_counts_are_the_rounded_response():
    s = Subject.random(12)
    a = random_poses(np.random.default_rng(5), 100)
    np.testing.assert_array_equal(
        s.sensor_counts(a, CG22), np.clip(np.rint(s.sensor_response(a, CG22)), 1, 255)
    )


def test_per_sensor_noise_scale_makes_some_channels_still():
    text = MINIMAL + "noise_scale = 0.0\n"  # appended to [sensors.index_mcp]
    s = Subject.from_toml(text)
    c = s.sensor_counts(np.tile(named_pose("flat"), (500, 1)), CG22, np.random.default_rng(0))
    i = CG22.sensors.index("index_mcp")
    assert np.ptp(c[:, i]) == 0
    assert np.ptp(c[:, CG22.sensors.index("index_pip")]) > 0


def test_dead_and_stuck_sensors_read_a_constant():
    text = MINIMAL.replace(
        "dead = []", "dead = ['index_pip', 'ring_mcp']\nstuck = { ring_mcp = 200 }"
    )
    s = Subject.from_toml(text)
    rng = np.random.default_rng(2)
    poses = random_poses(rng, 500)
    c = s.sensor_counts(poses, CG22, rng)
    pip, ring = CG22.sensors.index("index_pip"), CG22.sensors.index("ring_mcp")
    assert set(c[:, pip]) == {round(s.sensors["index_pip"].offset)}
    assert set(c[:, ring]) == {200}
    hr = s.sensor_counts(poses, CG3, rng, high_res=True)
    assert set(hr[:, ring]) == {3200}
    assert np.ptp(c[:, CG22.sensors.index("middle_pip")]) > 50  # the others still move


def test_coupling_moves_a_sensor_with_another_joint():
    s = Subject.from_toml(MINIMAL)
    i = CG22.sensors.index("index_mcp")
    base = s.sensor_response(_angles(index_mcp=30), CG22)[i]
    moved = s.sensor_response(_angles(index_mcp=30, middle_mcp=90), CG22)[i]
    assert moved - base == pytest.approx(6.0 * math.pi / 2)
    no_coupling = Subject.from_toml(MINIMAL.replace("{ middle_mcp = 6.0 }", "{}"))
    assert no_coupling.sensor_response(_angles(index_mcp=30, middle_mcp=90), CG22)[i] == (
        pytest.approx(no_coupling.sensor_response(_angles(index_mcp=30), CG22)[i])
    )


def test_random_subjects_have_the_documented_cross_couplings():
    s = Subject.random(21)
    for sensor, joints in {
        "index_middle_abd": ("index_mcp", "middle_mcp"),
        "middle_ring_abd": ("middle_mcp", "ring_mcp"),
        "ring_pinky_abd": ("ring_mcp", "pinky_mcp"),
        "thumb_rotation": ("thumb_tm_abd",),
        "thumb_index_abd": ("thumb_tm_flex",),
        "palm_arch": ("ring_cmc",),
    }.items():
        for joint in joints:
            assert abs(s.sensors[sensor].coupling[joint]) > 1.0, (sensor, joint)
    # and flexing the neighbouring MCPs moves an abduction sensor at a fixed spread
    i = CG22.sensors.index("middle_ring_abd")
    flat = s.sensor_response(_angles(), CG22)[i]
    flexed = s.sensor_response(_angles(middle_mcp=80, ring_mcp=80), CG22)[i]
    assert abs(flexed - flat) > 5.0


def test_response_is_non_linear():
    s = Subject.random(30)
    i = CG22.sensors.index("middle_pip")
    r = [s.sensor_response(_angles(middle_pip=d), CG22)[i] for d in (0.0, 50.0, 100.0)]
    bend = r[2] - 2 * r[1] + r[0]  # zero for a linear sensor
    assert bend == pytest.approx(2 * s.sensors["middle_pip"].curvature * math.radians(50) ** 2)
    curv = np.array([Subject.random(k).sensors["middle_pip"].curvature for k in range(40)])
    assert (curv < -1.0).mean() > 0.5  # bend sensors mostly saturate


def test_true_dip_applies_the_subjects_ratio():
    s = Subject.from_toml(MINIMAL)
    a = _angles(index_pip=90, middle_pip=60, ring_pip=30, pinky_pip=100, index_dip=5)
    out = s.true_dip(a)
    assert out[JOINT_INDEX["index_dip"]] == pytest.approx(0.62 * math.radians(90))
    assert out[JOINT_INDEX["middle_dip"]] == pytest.approx(0.70 * math.radians(60))
    assert out[JOINT_INDEX["pinky_dip"]] == pytest.approx(0.58 * math.radians(100))
    assert a[JOINT_INDEX["index_dip"]] == pytest.approx(math.radians(5))  # input untouched
    batch = s.true_dip(np.stack([a, a]))
    np.testing.assert_array_equal(batch[1], out)


def test_random_dip_ratios_are_individual_and_not_two_thirds():
    ratios = np.array([list(Subject.random(k).dip_ratio.values()) for k in range(60)])
    assert ratios.min() >= 0.55 and ratios.max() <= 0.80
    assert np.ptp(ratios) > 0.15
    assert not np.any(np.isclose(ratios, 2 / 3, atol=1e-6))


def test_a_full_range_of_motion_stays_mostly_inside_the_8_bit_scale():
    rng = np.random.default_rng(4)
    poses = random_poses(rng, 3000)
    extremes = np.stack([JOINT_LOWER, JOINT_UPPER])
    clipped, extreme_clipped = [], []
    for seed in range(30):
        s = Subject.random(seed)
        c = s.sensor_counts(poses, CG22, rng)
        clipped.append(((c <= 1) | (c >= 255)).mean())
        e = s.sensor_counts(extremes, CG22)
        extreme_clipped.append(((e <= 1) | (e >= 255)).mean())
    assert np.mean(clipped) < 0.01  # plausible postures: essentially never clipped
    assert np.mean(extreme_clipped) < 0.25  # every joint at its limit at once: mild clipping


def test_dead_sensors_are_occasional():
    with_dead = np.mean([bool(Subject.random(k).dead) for k in range(400)])
    assert 0.02 < with_dead <= 0.12
    assert DEAD_SENSOR_PROBABILITY <= 0.10


def test_random_gains_and_offsets_follow_the_nominal_glove():
    subjects = [Subject.random(k) for k in range(200)]
    for sensor in SENSORS_22:
        gains = np.array([s.sensors[sensor].gain for s in subjects])
        offsets = np.array([s.sensors[sensor].offset for s in subjects])
        g0, o0 = NOMINAL[sensor]
        assert np.all(np.sign(gains) == np.sign(g0)), sensor
        assert gains.max() / gains.min() < 1.81, sensor  # between users: up to ×1.8
        assert np.median(np.abs(gains)) == pytest.approx(abs(g0), rel=0.2), sensor
        assert np.ptp(offsets) < 41 + 30, sensor  # ±20 counts, plus what range-fitting moves


# --- the command ------------------------------------------------------------------------------


def test_subject_new_prints_a_loadable_file(capsys, tmp_path):
    assert cli_main(["subject", "new", "--seed", "17", "--name", "carol", "--hand", "left"]) == 0
    text = capsys.readouterr().out
    assert Subject.from_toml(text) == Subject.random(17, name="carol", hand="left")
    path = tmp_path / "carol.toml"
    path.write_text(text)
    assert cli_main(["subject", "show", str(path)]) == 0
    out = capsys.readouterr().out
    assert "carol" in out and "left" in out


def test_subject_show_reports_the_error_with_exit_2(capsys, tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[sensors.index_mcp]\ngain = 'steep'\n")
    assert cli_main(["subject", "show", str(path)]) == 2
    err = capsys.readouterr().err
    assert f"{path}: sensors.index_mcp.gain: must be a number" in err
    assert cli_main(["subject", "show", str(tmp_path / "missing.toml")]) == 2


def test_a_channel_can_have_its_own_12_bit_noise():
    s = Subject.from_toml(MINIMAL + "noise_high_res = 2.0\n")  # appended to [sensors.index_mcp]
    assert Subject.from_toml(s.to_toml()) == s
    c = s.sensor_counts(np.tile(named_pose("flat"), (4000, 1)), CG3, np.random.default_rng(1),
                        high_res=True)  # fmt: skip
    i = CG3.sensors.index("index_mcp")
    assert np.std(c[:, i]) == pytest.approx(2.0, rel=0.08)
    quiet = [k for k in range(CG3.n_sensors) if k != i]
    assert np.std(c[:, quiet], axis=0).max() < 0.6 * 2.0
