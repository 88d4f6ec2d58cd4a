"""The web console in a real browser: Debian's Chromium driven by Playwright (sync API) against a
real ``handeyed run --emulate``. Each test fails on any JavaScript error the page logs, and saves
screenshots of what it saw under ``$HANDEYED_ARTIFACTS`` (default ``test-artifacts/console``).

Without a browser these tests skip, except under ``CI=true``, where a missing browser fails
the run (``.ci/run`` installs it).
"""

from __future__ import annotations

import json
import os
import shutil
import threading
from pathlib import Path

import pytest
from conftest import free_tcp_port
from daemon_harness import Collector, DaemonProcess, client, query, subscribe, wait_status

from handeyed.hand import JOINT_NAMES
from handeyed.pipeline import Pipeline
from handeyed.profile.mapper import Mapper
from handeyed.profile.store import load_generic_profile
from handeyed.records import RawRecord

CHROMIUM = os.environ.get("HANDEYED_CHROMIUM", "/usr/bin/chromium")
ARTIFACTS = Path(os.environ.get("HANDEYED_ARTIFACTS",
                                Path(__file__).resolve().parents[1] / "test-artifacts" / "console"))  # fmt: skip
PREFIX = "handeyed/right"
TOKEN = "browser-token-0123456789"


def _browser_missing() -> str | None:
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "playwright is not installed"
    if not (shutil.which(CHROMIUM) or Path(CHROMIUM).exists()):
        return f"no Chromium at {CHROMIUM} (apt-get install -y --no-install-recommends chromium)"
    return None


_MISSING = _browser_missing()
if _MISSING and os.environ.get("CI") == "true":
    raise RuntimeError(f"the console's browser tests need a browser under CI: {_MISSING}")
pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(_MISSING is not None, reason=_MISSING or "")]  # fmt: skip


@pytest.fixture(scope="module")
def browser():
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        chromium = p.chromium.launch(executable_path=CHROMIUM)
        yield chromium
        chromium.close()


class Console:
    """A daemon with its console on a free port, and a page open on it that records errors."""

    def __init__(self, browser, zenoh_endpoint: str, *args: str, env: dict | None = None):
        self.port = free_tcp_port()
        self.url = f"http://127.0.0.1:{self.port}/"
        self.daemon = DaemonProcess(zenoh_endpoint, "--emulate", *args, env={
            "HANDEYED_CONSOLE_ENABLED": "true", "HANDEYED_CONSOLE_LISTEN": f"127.0.0.1:{self.port}",
            **(env or {}),
        })  # fmt: skip
        self.browser = browser
        self.errors: list[str] = []

    def __enter__(self):
        self.daemon.__enter__()
        self.session = client(self.daemon.endpoint)
        wait_status(self.session, f"{PREFIX}/status", lambda s: s["link"] == "streaming")
        self.context = self.browser.new_context(viewport={"width": 1280, "height": 900})
        self.page = self.context.new_page()
        self.page.on("pageerror", lambda err: self.errors.append(f"pageerror: {err}"))
        self.page.on("console", lambda m: m.type == "error" and self.errors.append(m.text))
        return self

    def open(self, hash_: str = "", query: str = "") -> None:
        self.page.goto(f"{self.url}{query}#{hash_}")

    def screenshot(self, name: str) -> Path:
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        path = ARTIFACTS / f"{name}.png"
        self.page.screenshot(path=str(path), full_page=True)
        return path

    def status(self) -> dict:
        [(ok, status)] = query(self.session, f"{PREFIX}/status")
        assert ok == "ok"
        return status

    def __exit__(self, *exc):
        self.context.close()
        self.session.close()
        self.daemon.__exit__(*exc)


def wait_js(page, expression: str, timeout_ms: int = 20_000):
    page.wait_for_function(expression, timeout=timeout_ms)


def test_the_live_page_animates_the_hand_and_logs_no_error(browser, zenoh_endpoint):
    with Console(browser, zenoh_endpoint) as c:
        c.open("live")
        wait_js(c.page, "window.handeyedConsole.messages > 5")
        canvas = c.page.locator("#skeleton")
        first = canvas.screenshot()
        wait_js(c.page, f"window.handeyedConsole.messages > {c.page.evaluate('window.handeyedConsole.messages') + 20}")
        second = canvas.screenshot()
        assert first != second, "the skeleton did not move between two screenshots"
        c.page.wait_for_selector("#link.streaming")
        c.page.wait_for_selector("#camera[src^='data:image/jpeg']")  # the synthetic camera's view
        assert "markers found" in c.page.text_content("#camera-check")
        c.screenshot("live")
        for page in ("calibrate", "profiles", "trims", "status"):
            c.open(page)
            c.page.wait_for_selector(f"#page-{page}:not([hidden])")
            c.page.wait_for_timeout(300)  # let the page draw what it fetched
            c.screenshot(page)
        assert "rate_hz" in c.page.text_content("#status")
        assert c.errors == []


def test_a_trim_slider_changes_the_streamed_angle(browser, zenoh_endpoint):
    joint, gain = "index_mcp", 0.6
    with Console(browser, zenoh_endpoint, env={"HANDEYED_FILTER_ENABLED": "false"}) as c:
        c.open("trims")
        slider = c.page.locator(f"input[data-joint={joint}]")
        slider.wait_for()
        slider.fill(str(gain))
        wait_status(c.session, f"{PREFIX}/status", lambda s: s["gains"][joint] == gain)
        # Every streamed angle of the joint is now the trimmed map of its record's counts.
        joints, raw = Collector(), Collector()
        subs = [subscribe(c.session, f"{PREFIX}/joints", joints),
                subscribe(c.session, f"{PREFIX}/raw", raw)]  # fmt: skip
        try:
            raw.wait_for(lambda s: len(s) >= 30)
            seen = {m["seq"]: m for m in joints.wait_for(lambda s: len(s) >= 30)}
        finally:
            for sub in subs:
                sub.undeclare()
        status = c.status()
        mapper = Mapper.from_profile(load_generic_profile("cg2-22"), status["glove"]["sensors"])
        mapper.set_gain(joint, gain)
        pipeline = Pipeline(mapper, None, "right")
        pairs = [(seen[r["seq"]], r) for r in raw.samples if r["seq"] in seen]
        assert len(pairs) >= 20
        for sample, record in pairs:
            expected = pipeline.process(RawRecord(record["seq"], record["t_ns"],
                                                  tuple(record["sensors"])))  # fmt: skip
            assert sample["angles"][joint] == pytest.approx(
                float(expected.angles[JOINT_NAMES.index(joint)]), abs=1e-9)
        # the shipped generic profile cannot be written: the page says so in words
        c.page.click("#trims-save")
        c.page.wait_for_selector("#error:not([hidden])")
        assert "not saved" in c.page.text_content("#error")
        c.screenshot("trims-refused-save")
        assert c.errors == [] or all("409" in e for e in c.errors)


def test_a_quick_calibration_by_clicks_ends_with_the_new_profile_active(browser, zenoh_endpoint):
    with Console(browser, zenoh_endpoint) as c:
        c.open("calibrate")
        c.page.fill("#cal-subject", "alice")
        c.page.check("#cal-stills")  # the video session is the default
        c.page.check("#cal-quick")
        c.page.click("#cal-start-button")
        c.page.wait_for_selector("#cal-prompt[src^='blob:']")
        c.page.wait_for_selector("#cal-camera[src^='data:image/jpeg']")
        c.screenshot("calibrate-step")
        c.page.wait_for_selector("text=every pose is done: fit now", timeout=150_000)
        c.page.click("#cal-fit")
        c.page.wait_for_selector("#cal-table tr:nth-child(2)", timeout=60_000)
        c.screenshot("calibrate-fit")
        c.page.click("#cal-activate")
        c.page.wait_for_selector("text=active: alice")
        # Activate is one click that activates and then ends the session (two requests): wait
        # for the second too, not just for the first's effect
        status = wait_status(c.session, f"{PREFIX}/status",
                             lambda s: s["calibration"]["name"] == "alice"
                             and s["calibration_mode"]["state"] == "idle")  # fmt: skip
        assert status["calibration"]["id"].startswith("alice-")
        assert status["calibration_mode"]["state"] == "idle"

        # the glove put on again: the quick re-don from the same page shifts alice's offsets
        c.page.click("#cal-redo")
        c.page.wait_for_selector("text=re-done: alice-redo-", timeout=90_000)
        status = wait_status(c.session, f"{PREFIX}/status",
                             lambda s: s["calibration"]["id"].startswith("alice-redo-"))  # fmt: skip

        # a trim saved into the new profile
        c.open("trims")
        c.page.locator("input[data-joint=middle_pip]").fill("1.2")
        c.page.click("#trims-save")
        c.page.wait_for_selector("text=saved 1 trim(s)")
        saved = json.loads(Path(status["calibration"]["path"]).read_text())
        assert saved["joints"]["middle_pip"]["gain"] == 1.2

        # profiles: back to generic, then alice deleted after a confirmation
        c.open("profiles")
        c.page.click("button[data-activate=generic]")
        wait_status(c.session, f"{PREFIX}/status", lambda s: s["calibration"]["name"] == "generic")
        confirmed = threading.Event()

        def accept(dialog):
            confirmed.set()
            dialog.accept()

        c.page.once("dialog", accept)
        c.page.click("button[data-delete=alice]")
        c.page.wait_for_selector("tr[data-profile=alice]", state="detached")
        assert confirmed.is_set() and not Path(status["calibration"]["path"]).exists()
        c.screenshot("profiles")
        assert c.errors == []


def test_a_short_video_calibration_by_clicks_follows_the_animation_to_an_active_profile(
        browser, zenoh_endpoint):  # fmt: skip
    with Console(browser, zenoh_endpoint) as c:
        c.open("calibrate")
        assert c.page.is_checked("#cal-video")  # the default
        # a refusal from the daemon is shown in words
        c.page.fill("#cal-subject", "vic")
        c.page.fill("#cal-segments", "99")
        c.page.click("#cal-start-button")
        c.page.wait_for_function(
            "document.getElementById('error').textContent.includes(\"'segments' must be 1..\")"
        )
        # the first segment of the guided motion, with 40 s of the user's time: what it
        # leaves after the segment (far more than the guidance's fit takes on a loaded
        # machine) goes to the parts the fit is least sure of
        c.page.fill("#cal-segments", "1")
        c.page.fill("#cal-budget-s", "40")
        c.page.click("#cal-start-button")
        first = wait_status(c.session, f"{PREFIX}/status",
                            lambda s: s["calibration_mode"]["mode"] == "video")  # fmt: skip
        segment = first["calibration_mode"]["next_segment"]
        assert c.page.text_content("#cal-seg-words") == segment["prompt"]
        assert "segment 1 of 1" in c.page.text_content("#cal-seg-count")
        assert first["calibration_mode"]["budget_s"] == 40
        # the page's "time used … of 40 s"
        c.page.wait_for_function("document.getElementById('cal-budget').textContent === '40'")
        # the animation plays while the daemon records: the canvas moves, the time runs, the
        # camera shows the segment's view
        playing = "window.handeyedVideo.t0 !== null && performance.now() - window.handeyedVideo.t0"
        wait_js(c.page, f"{playing} > 1500")
        c.page.uncheck("#cal-auto")  # after this segment, wait (and fit with what it gave)
        canvas = c.page.locator("#cal-anim")
        early = canvas.screenshot()
        wait_js(c.page, f"{playing} > 3000")
        assert canvas.screenshot() != early, "the animated prompt did not move"
        assert float(c.page.text_content("#cal-used")) > 1.0
        c.page.wait_for_function(
            "document.getElementById('cal-markers').textContent.startsWith('side radial view')"
        )
        c.screenshot("calibrate-video")
        wait_js(c.page, "window.handeyedVideo.history.length >= 1", timeout_ms=60_000)
        take = c.page.evaluate("window.handeyedVideo.history[0]")
        assert take["segment"] == segment["name"] and take["frames"] > 0
        line = c.page.text_content("#cal-history li")
        assert f"{take['labelled']} of {take['frames']} frames labelled" in line
        # the guidance plays a part of it again: the page says why, beside its prompt
        assert take["again"] and "is still uncertain (±" in take["why"], take
        c.page.wait_for_selector("#cal-why:not([hidden])")
        assert take["why"] in c.page.text_content("#cal-why")
        assert take["why"] in line
        assert "segment 2 of " in c.page.text_content("#cal-seg-count")
        assert c.page.is_enabled("#cal-record")
        # the labels per joint the page shows are the daemon's
        labels = c.status()["calibration_mode"]["labels"]
        assert labels and sum(v["count"] for v in labels.values()) > 0
        shown = {row.get_attribute("data-joint"): int(row.locator("td").nth(1).text_content())
                 for row in c.page.locator("#cal-labels tr[data-joint]").all()}  # fmt: skip
        assert shown == {j: v["count"] for j, v in labels.items()}
        c.screenshot("calibrate-video-labels")
        c.page.click("#cal-fit")
        c.page.wait_for_selector("#cal-table tr:nth-child(2)", timeout=60_000)
        assert "camera latency" in c.page.text_content("#cal-fit-note")
        c.page.click("#cal-activate")
        status = wait_status(c.session, f"{PREFIX}/status",
                             lambda s: s["calibration"]["name"] == "vic"
                             and s["calibration_mode"]["state"] == "idle")  # fmt: skip
        assert status["calibration"]["id"].startswith("vic-")
        c.page.wait_for_selector("text=active: vic")
        # the one refusal asked for above, and nothing else
        assert len(c.errors) == 1 and "409" in c.errors[0], c.errors


def test_a_wrong_token_is_refused_and_the_right_one_opens_the_console(browser, zenoh_endpoint):
    with Console(browser, zenoh_endpoint, env={"HANDEYED_CONSOLE_TOKEN": TOKEN}) as c:
        c.open("live")
        c.page.wait_for_selector("#login:not([hidden])")
        assert "wrong token" in c.page.text_content("#error") or "needs a token" in c.page.text_content("#error")
        c.page.fill("#token", "not-the-token")
        c.page.click("#login button")
        c.page.wait_for_selector("#login:not([hidden])")
        c.page.wait_for_function("document.getElementById('error').textContent.includes('wrong token')")
        c.screenshot("token-refused")
        c.page.fill("#token", TOKEN)
        c.page.click("#login button")
        wait_js(c.page, "window.handeyedConsole.messages > 5")
        c.page.wait_for_selector("#link.streaming")
        # the browser logged the refusals (401) and nothing else
        assert all("401" in e for e in c.errors), c.errors
