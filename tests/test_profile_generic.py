"""The shipped generic profiles: reproducible from code, plausible on the average subject."""

from __future__ import annotations

import numpy as np
import pytest

from handeyed.gloves import GLOVE_MODELS, glove_model
from handeyed.hand import JOINT_NAMES
from handeyed.profile import Mapper
from handeyed.profile.store import load_generic_profile, shipped_generic_path
from handeyed.synthetic.generic import build_generic_profile, main

pytest.importorskip("handeyed.emulator.subject")


def _numbers(profile) -> dict[str, np.ndarray]:
    return {name: np.array([j.intercept, *j.coef, j.gain]) for name, j in profile.joints.items()}


@pytest.mark.parametrize("model", list(GLOVE_MODELS))
def test_committed_file_equals_what_the_code_builds(model: str) -> None:
    shipped = load_generic_profile(model)
    built = build_generic_profile(model)
    # everything but the fitted numbers is identical; those agree to rounding
    assert shipped.to_dict()["glove"] == built.to_dict()["glove"]
    assert shipped.id == built.id == f"generic-{model}"
    assert dict(shipped.dip_ratio) == dict(built.dip_ratio)
    assert {n: (j.model, j.sensors) for n, j in shipped.joints.items()} == {
        n: (j.model, j.sensors) for n, j in built.joints.items()
    }
    a, b = _numbers(shipped), _numbers(built)
    for name in a:
        np.testing.assert_allclose(a[name], b[name], rtol=1e-9, atol=1e-12, err_msg=name)


def test_generic_maps_the_average_subject_within_a_few_degrees() -> None:
    from handeyed.emulator.subject import Subject
    from handeyed.poses import random_poses

    subject = Subject.default()
    poses = random_poses(np.random.default_rng(123), 300, subject=subject)
    for name in GLOVE_MODELS:
        model = glove_model(name)
        counts = subject.sensor_counts(poses, model, high_res=model.bits == 12)
        mapper = Mapper.from_profile(load_generic_profile(name), model.sensors, bits=model.bits)
        error = np.degrees(mapper.map_batch(counts) - poses)
        rmse = np.sqrt(np.mean(error**2, axis=0))
        assert rmse.max() < 4.0, dict(zip(JOINT_NAMES, rmse.round(2), strict=True))
        assert mapper.missing == ()


def test_eighteen_sensor_generic_derives_dip_from_pip() -> None:
    profile = load_generic_profile("cg2-18")
    assert all(
        profile.joints[f"{f}_dip"].model == "ratio" for f in ("index", "middle", "ring", "pinky")
    )
    assert set(profile.dip_ratio.values()) == {2 / 3}
    assert load_generic_profile("cg2-22").joints["index_dip"].sensors == ("index_dip",)


def test_regenerate_into_a_directory(tmp_path, capsys) -> None:
    assert main(["-o", str(tmp_path), "cg2-18"]) == 0
    written = tmp_path / "generic-cg2-18.json"
    assert written.read_text() == build_generic_profile("cg2-18").to_json()
    assert str(written) in capsys.readouterr().out
    assert shipped_generic_path("cg2-22").name == "generic.json"
    with pytest.raises(KeyError, match="unknown glove model"):
        shipped_generic_path("cg9")
