import numpy as np
import pytest

from handeyed import gloves, hand


def test_sensor_lists_follow_protocol_order():
    assert len(hand.SENSORS_22) == 22 and len(hand.SENSORS_18) == 18
    assert hand.SENSORS_22[0] == "thumb_rotation" and hand.SENSORS_22[-1] == "wrist_yaw"
    assert not any(s.endswith("_dip") for s in hand.SENSORS_18)
    bits = [hand.SENSOR_MASK_BIT[s] for s in hand.SENSORS_22]
    assert bits == sorted(bits) and 7 not in bits
    mask18 = sum(1 << hand.SENSOR_MASK_BIT[s] for s in hand.SENSORS_18)
    mask22 = sum(1 << hand.SENSOR_MASK_BIT[s] for s in hand.SENSORS_22)
    assert mask18 == gloves.MASK_18 and mask22 == gloves.MASK_22


def test_joints_are_the_papers_23_plus_wrist():
    assert len(hand.POSTURE_JOINTS) == 23 and len(hand.JOINT_NAMES) == 25
    assert (hand.JOINT_LOWER < hand.JOINT_UPPER).all()
    m18, m22 = gloves.glove_model("cg2-18"), gloves.glove_model("cg2-22")
    for j in hand.JOINTS:
        for s in hand.paper_sensors(j.name, m22):
            assert s in hand.SENSORS_22
    assert hand.paper_sensors("index_dip", m18) == ()
    assert hand.paper_sensors("index_dip", m22) == ("index_dip",)
    assert hand.paper_sensors("middle_abd", m18) == ("index_middle_abd", "middle_ring_abd")


def test_unknown_model_names_the_known_ones():
    with pytest.raises(KeyError, match="cg2-18"):
        gloves.glove_model("cg9")


def test_forward_kinematics_flat_hand_and_flexion():
    flat = hand.forward_kinematics({}, hand_length=185.0)
    assert set(flat) == set(hand.POINT_NAMES)
    # A flat hand lies in the z = 0 plane (thumb excepted) and the middle tip is near 185 mm.
    assert 160 < flat["middle_tip"][1] < 190
    assert abs(flat["index_tip"][2]) < 1e-9
    bent = hand.forward_kinematics({"index_mcp": np.pi / 2}, hand_length=185.0)
    # Flexion moves the finger toward the palm (-z) and keeps link lengths.
    assert bent["index_tip"][2] < -40
    for fk in (flat, bent):
        seg = np.linalg.norm(fk["index_pip"] - fk["index_mcp"])
        assert seg == pytest.approx(0.265 * 185.0)
    spread = hand.forward_kinematics({"index_abd": 0.3}, hand_length=185.0)
    assert spread["index_tip"][0] > flat["index_tip"][0]  # radial is +x on a right hand
    left = hand.forward_kinematics({"index_abd": 0.3}, hand_length=185.0, hand="left")
    assert left["index_tip"][0] == pytest.approx(-spread["index_tip"][0])


def test_sensor_primary_matrix_shapes():
    a = hand.sensor_primary_matrix(hand.SENSORS_18)
    assert a.shape == (18, 25)
    row = a[hand.SENSORS_18.index("index_middle_abd")]
    assert row[hand.JOINT_INDEX["index_abd"]] == 1 and row[hand.JOINT_INDEX["middle_abd"]] == -1
