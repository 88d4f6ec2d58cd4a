"""Profile names → files, and the shipped generic profiles."""

import json

import pytest

from handeyed.errors import CalibrationError
from handeyed.profile.store import ProfileStore, shipped_dir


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
