"""The fitter on real CyberGlove III counts (ltaquet-cg3, read in place, skipped when absent).

The recording's angles are a vendor-style per-user calibration of its raw counts,
``angle = -gain × (raw8 - offset)`` on the flexion channels (the dataset README verifies this
bit-exactly), so the paper's one-to-one regression must recover that calibration from real
counts to rounding, the whole-profile fit must keep the paper model there, and the channel
with no sensor (saturated at the rail) must be reported dead.
"""

from __future__ import annotations

import numpy as np
import pytest

from handeyed.calibration.fit import FitData, fit_joint, fit_profile
from handeyed.hand import JOINT_INDEX, JOINT_NAMES, SENSORS_18

pytestmark = pytest.mark.dataset

#: Recording column → our sensor name (columns named in the dataset README).
_COLUMN = {
    "thumb_rotation": 0, "thumb_mcp": 1, "thumb_ip": 2, "thumb_index_abd": 3,
    "index_mcp": 4, "index_pip": 5, "middle_mcp": 8, "middle_pip": 9,
    "index_middle_abd": 11, "ring_mcp": 12, "ring_pip": 13, "middle_ring_abd": 15,
    "pinky_mcp": 16, "pinky_pip": 17, "ring_pinky_abd": 19, "palm_arch": 20,
    "wrist_pitch": 21, "wrist_yaw": 7,
}  # fmt: skip
_FLEXION = ("thumb_mcp", "thumb_ip", "index_mcp", "index_pip", "middle_mcp", "middle_pip",
            "ring_mcp", "ring_pip", "pinky_mcp", "pinky_pip")  # fmt: skip


@pytest.fixture(scope="module")
def brian(datasets):
    sio = pytest.importorskip("scipy.io")
    folder = datasets / "ltaquet-cg3" / "raw_calibrated"
    if not (folder / "Brian_indiv.mat").is_file():
        pytest.skip(f"{folder}/Brian_indiv.mat not present")
    rec = sio.loadmat(folder / "Brian_indiv.mat")
    cal = sio.loadmat(folder / "Brian_C_right_cal.mat")
    raw8 = (rec["rawData"].astype(np.int64) >> 4).astype(float)
    return raw8, rec["angles"], cal["gains"].ravel(), cal["offsets"].ravel()


def test_paper_regression_recovers_the_vendor_calibration(brian):
    raw8, angles, gains, offsets = brian
    for name in _FLEXION:
        c = _COLUMN[name]
        intercept, coef = fit_joint("linear", raw8[:, c], angles[:, c])
        assert coef[0] == pytest.approx(-gains[c], rel=1e-9), name
        assert intercept == pytest.approx(gains[c] * offsets[c], rel=1e-9), name


def test_profile_fit_on_real_counts(brian):
    raw8, angles, _, _ = brian
    counts = np.column_stack([raw8[:, _COLUMN[s]] for s in SENSORS_18] + [raw8[:, 6]])
    sensors = (*SENSORS_18, "index_dip")  # the recording's no-sensor DIP column, for the test
    labels = np.full((len(raw8), len(JOINT_NAMES)), np.nan)
    for name in _FLEXION:
        labels[:, JOINT_INDEX[name]] = angles[:, _COLUMN[name]]
    data = FitData(sensors, counts, labels, glove_model="custom", subject="Brian_C")
    result = fit_profile(data, models=("linear", "ridge", "poly"))
    assert dict(result.dead_sensors).keys() == {"index_dip"}
    assert "high rail" in dict(result.dead_sensors)["index_dip"]
    assert result.excluded_captures == []
    for name in _FLEXION:
        assert result.chosen[name] == "linear", name
        assert result.fit_of(name).cv_rmse_deg < 1e-6, name
    assert set(result.profile["joints"]) >= set(_FLEXION)
