"""Where handeyed writes when the configuration does not say (handeyed.paths)."""

from pathlib import Path

from handeyed.config import CalibrationConfig
from handeyed.paths import profile_dir, session_dir, state_dir


def test_the_state_directory_is_systemds_then_xdgs_then_the_home_default():
    assert state_dir({"STATE_DIRECTORY": "/var/lib/handeyed:/var/lib/other"}) == Path(
        "/var/lib/handeyed"
    )
    assert state_dir({"XDG_STATE_HOME": "/x/state"}) == Path("/x/state/handeyed")
    home_default = Path.home() / ".local" / "state" / "handeyed"
    assert state_dir({}) == home_default
    assert state_dir({"XDG_STATE_HOME": "relative/ignored"}) == home_default  # the XDG rule


def test_configured_directories_win_and_sessions_follow_the_profile_dir():
    env = {"STATE_DIRECTORY": "/var/lib/handeyed"}
    default = CalibrationConfig()
    assert profile_dir(default, env) == Path("/var/lib/handeyed/profiles")
    assert session_dir(default, env) == Path("/var/lib/handeyed/sessions")
    own = CalibrationConfig(profile_dir="/srv/gloves")
    assert profile_dir(own, env) == Path("/srv/gloves")
    assert session_dir(own, env) == Path("/srv/gloves/sessions")
    both = CalibrationConfig(profile_dir="/srv/gloves", session_dir="~/sessions")
    assert session_dir(both, env) == Path.home() / "sessions"
