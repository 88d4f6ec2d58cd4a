"""``handeyed fit SESSION_DIR -o PROFILE``: a stored session in, a valid profile and report out."""

import numpy as np
import pytest

from handeyed.calibration.session import Session
from handeyed.cli import main
from handeyed.emulator.subject import Subject
from handeyed.gloves import GLOVE_MODELS
from handeyed.hand import JOINT_NAMES
from handeyed.poses import random_poses
from handeyed.profile.format import Profile
from handeyed.records import CapturePose


def make_session(path, n=60, seed=3):
    subject = Subject.random(seed)
    model = GLOVE_MODELS["cg2-22"]
    rng = np.random.default_rng(seed)
    session = Session.create(path, subject=subject.name, glove={"model": "cg2-22",
                             "sensors": list(model.sensors), "hand": "right", "bits": 8},
                             camera={"source": "synthetic"}, poses=[CapturePose("random", "back", {})])
    poses = random_poses(rng, n, subject=subject)
    for i, pose in enumerate(poses):
        samples = np.stack([subject.sensor_counts(pose, model, rng) for _ in range(5)])
        labels = pose + rng.normal(0, np.radians(1.0), pose.shape)  # a decent vision pipeline
        session.add_capture(pose=f"random{i}", view="back", t_ns=list(range(5)), seq=list(range(5)),
                            sensors=samples, frame_t_ns=None,
                            vision={"angles": dict(zip(JOINT_NAMES, labels.tolist(), strict=True)),
                                    "confidence": {j: 1.0 for j in JOINT_NAMES}},
                            truth=dict(zip(JOINT_NAMES, pose.tolist(), strict=True)))
    return session, subject, model


def test_fit_writes_a_valid_profile_that_beats_generic(tmp_path, capsys):
    session, subject, model = make_session(tmp_path / "session")
    out = tmp_path / "alice.json"
    assert main(["fit", str(tmp_path / "session"), "-o", str(out), "--id", "alice-1"]) == 0
    text = capsys.readouterr().out
    assert "index_mcp" in text and "alice-1" in text
    profile = Profile.load(out)
    assert profile.id == "alice-1"

    from handeyed.profile.mapper import Mapper

    mapper = Mapper.from_profile(profile, model.sensors)
    rng = np.random.default_rng(99)
    held_out = random_poses(rng, 300, subject=subject)
    counts = subject.sensor_counts(held_out, model, rng)
    err = np.degrees(mapper.map_batch(counts.astype(float)) - held_out)
    flex = [JOINT_NAMES.index(j) for j in ("index_mcp", "middle_pip", "ring_mcp")]
    assert np.sqrt(np.mean(err[:, flex] ** 2)) < 5.0


def test_fit_errors_are_one_line_exit_2(tmp_path, capsys):
    assert main(["fit", str(tmp_path / "nope"), "-o", str(tmp_path / "p.json")]) == 2
    assert "session.json" in capsys.readouterr().err
    Session.create(tmp_path / "empty", subject="x", glove={"model": "cg2-22", "sensors": [], "hand": "right"},
                   camera={}, poses=[])
    assert main(["fit", str(tmp_path / "empty"), "-o", str(tmp_path / "p.json")]) == 2
    assert "no captures" in capsys.readouterr().err
    assert not (tmp_path / "p.json").exists()


def test_fit_offers_exactly_the_fitters_models_and_says_how_many(capsys):
    from handeyed.calibration.fit import MODELS
    from handeyed.commands.fit import FIT_MODELS

    assert FIT_MODELS == MODELS
    with pytest.raises(SystemExit):
        main(["fit", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert f"default all {len(MODELS)}" in text and "four" not in text
