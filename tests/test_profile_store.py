"""Profile names → files, the shipped generic profiles, and the generic map as a fit prior."""

import json

import numpy as np
import pytest

from handeyed.calibration.profile import Profile
from handeyed.errors import CalibrationError
from handeyed.profiles import ProfileStore, shipped_dir


@pytest.mark.parametrize(
    ("model", "bits", "expected"),
    [("cg2-22", 8, "generic-cg2-22"), ("cg2-18", 8, "generic-cg2-18"),
     ("cg3", 8, "generic-cg2-22"), ("cg3", 12, "generic-cg3")],
)
def test_generic_resolves_to_the_glove_s_own(tmp_path, model, bits, expected):
    for directory in (None, tmp_path):  # the shipped directory, or one without generic.json
        profile, _ = ProfileStore(directory, model, bits).load("generic")
        assert profile.id == expected


def test_a_directory_s_own_generic_wins(tmp_path):
    data = json.loads((shipped_dir() / "generic.json").read_text())
    data["id"] = "site-generic"
    (tmp_path / "generic.json").write_text(json.dumps(data))
    assert ProfileStore(tmp_path, "cg2-22").load("generic")[0].id == "site-generic"


@pytest.mark.parametrize("name", ["../etc/passwd", "/abs", "a/b", "", ".hidden"])
def test_names_are_never_paths(tmp_path, name):
    with pytest.raises(CalibrationError, match="not a profile name"):
        ProfileStore(tmp_path, "cg2-22").path_of(name)


def test_missing_profile_names_the_file(tmp_path):
    with pytest.raises(CalibrationError, match="nobody.json: no such profile"):
        ProfileStore(tmp_path, "cg2-22").load("nobody")


def test_prior_kept_where_it_maps_the_labels_better():
    from handeyed.calibration.fit import FitData, fit_profile
    from handeyed.calibration.refit import keep_prior_where_better
    from handeyed.emulator.motion import random_poses
    from handeyed.emulator.subject import Subject
    from handeyed.hand import GLOVE_MODELS

    generic, _ = ProfileStore(None, "cg2-22").load("generic")
    subject = Subject.default()  # the generic profile is this subject's map
    model = GLOVE_MODELS["cg2-22"]
    rng = np.random.default_rng(1)
    poses = random_poses(rng, 12, subject=subject)
    counts = subject.sensor_counts(poses, model, rng).astype(float)
    labels = poses + np.radians(rng.normal(0, 4.0, poses.shape))  # few, noisy labels
    data = FitData(model.sensors, counts, labels)
    result = fit_profile(data)
    profile, kept = keep_prior_where_better(dict(result.profile), generic, data, result)
    assert kept, "with 12 noisy labels the generic map should beat some fitted joints"
    for joint, rmse in kept.items():
        assert profile["joints"][joint]["fit"]["source"] == generic.id
        assert rmse <= result.profile["joints"][joint]["fit"]["cv_rmse_deg"]
    Profile.from_dict(profile)  # still a valid profile
    assert set(profile["joints"]) == set(result.profile["joints"])
