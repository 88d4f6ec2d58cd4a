"""The web console's HTTP/WebSocket API on a real daemon (``handeyed run --emulate``), with real
HTTP and WebSocket clients (aiohttp) on loopback: the same control service as Zenoh, the guard
(host, origin, token), bad requests, and a console that cannot listen."""

from __future__ import annotations

import asyncio
import json
import subprocess
import sys
import time

import aiohttp
import pytest
from conftest import free_tcp_port
from daemon_harness import DaemonProcess, client, query, wait_status

from handeyed.console.stream import JITTER_NS
from handeyed.hand import JOINT_NAMES

PREFIX = "handeyed/right"
TOKEN = "s3cret-token-0123456789"


def console_env(port: int, **extra: str) -> dict[str, str]:
    return {"HANDEYED_CONSOLE_ENABLED": "true", "HANDEYED_CONSOLE_LISTEN": f"127.0.0.1:{port}",
            **extra}  # fmt: skip


async def wait_console(base: str, headers: dict[str, str] | None = None, timeout: float = 30.0):
    """The console's status once it answers and the glove streams."""
    deadline = time.monotonic() + timeout
    async with aiohttp.ClientSession() as http:
        while time.monotonic() < deadline:
            try:
                async with http.get(f"{base}/api/status", headers=headers) as r:
                    if r.status == 200:
                        status = await r.json()
                        if status["link"] == "streaming":
                            return status
            except aiohttp.ClientConnectionError:
                pass
            await asyncio.sleep(0.1)
    raise AssertionError("the console never answered")


@pytest.fixture
def console(zenoh_endpoint):
    port = free_tcp_port()
    with DaemonProcess(zenoh_endpoint, "--emulate", env=console_env(port)) as daemon:
        yield daemon, f"http://127.0.0.1:{port}"


async def test_the_api_answers_as_the_zenoh_queryables_do(console):
    daemon, base = console
    await wait_console(base)
    session = client(daemon.endpoint)
    try:
        async with aiohttp.ClientSession() as http:
            async with http.get(f"{base}/api/calibration") as r:
                assert r.status == 200
                over_http = await r.json()
            [(ok, over_zenoh)] = query(session, f"{PREFIX}/calibration")
            assert ok == "ok" and over_http == over_zenoh
            async with http.get(f"{base}/api/profiles") as r:
                profiles = await r.json()
            [(_, zenoh_profiles)] = query(session, f"{PREFIX}/profiles")
            assert profiles == zenoh_profiles and profiles["active"] == "generic"
            body = {"joint": "index_mcp", "gain": 1.25}
            async with http.post(f"{base}/api/control/gain", json=body) as r:
                assert r.status == 200
                assert await r.json() == {"ok": True, "joint": "index_mcp", "gain": 1.25,
                                          "saved": False}  # fmt: skip
            [(ok, reply)] = query(session, f"{PREFIX}/control/gain", json.dumps(body))
            assert ok == "ok" and reply == {"ok": True, "joint": "index_mcp", "gain": 1.25,
                                            "saved": False}  # fmt: skip
            async with http.get(f"{base}/api/status") as r:
                status = await r.json()
            assert status["gains"]["index_mcp"] == 1.25
            assert status["outputs"]["console"]["listening"] is True
    finally:
        session.close()


async def test_bad_requests_get_their_reason_and_the_stream_goes_on(console):
    daemon, base = console
    await wait_console(base)
    async with aiohttp.ClientSession() as http:
        cases = [
            ("POST", "/api/control/gain", b"{not json", 409, "JSON"),
            ("POST", "/api/control/gain", b'{"joint": "index_mcp", "gain": "x"}', 409, "'gain'"),
            ("POST", "/api/control/gain", b"[1, 2]", 409, "object"),
            ("POST", "/api/control/profile", b'{"name": "../../etc/passwd"}', 409, "no paths"),
            ("POST", "/api/control/profile/delete", b'{"name": "generic"}', 409, "active"),
            ("POST", "/api/control/shutdown", b"{}", 404, "unknown request"),
            ("POST", "/api/control/status", b"{}", 404, "unknown request"),
            ("GET", "/api/prompt/..%2F..%2Fetc%2Fpasswd", None, 404, "unknown pose"),
            ("GET", "/static/..%2Fserver.py", None, 404, "no page"),
            ("GET", "/static/nothing.js", None, 404, "no page"),
        ]
        for method, path, data, code, words in cases:
            async with http.request(method, f"{base}{path}", data=data) as r:
                text = await r.text()
                assert r.status == code, (path, text)
                assert words in json.loads(text)["error"], (path, text)
        async with http.post(f"{base}/api/control/gain", data=b"x" * 100_000) as r:
            assert r.status == 413
    status = await wait_console(base)
    assert status["state"] == "running" and status["link"] == "streaming"


async def test_the_stream_sends_hello_then_samples_at_the_asked_rate(console):
    daemon, base = console
    await wait_console(base)
    async with (
        aiohttp.ClientSession() as http,
        http.ws_connect(f"{base}/api/stream?rate_hz=10") as ws,
    ):
        hello = json.loads((await ws.receive()).data)
        assert hello["type"] == "hello" and hello["joints"] == list(JOINT_NAMES)
        assert hello["rate_hz"] == 10.0 and len(hello["bones"]) == len(hello["points"]) - 1
        samples = []
        while len(samples) < 6:
            msg = json.loads((await ws.receive(timeout=10)).data)
            if msg["type"] == "sample":
                samples.append(msg)
        # 10 Hz of a 100 Hz glove: the k-th sample is on the client's 100 ms grid (record clock)
        t0 = samples[0]["t_ns"]
        assert all(m["t_ns"] - t0 >= k * 100_000_000 - JITTER_NS
                   for k, m in enumerate(samples)), [m["t_ns"] - t0 for m in samples]  # fmt: skip
        assert len(samples[0]["angles"]) == len(JOINT_NAMES)
        assert len(samples[0]["points"]) == len(hello["points"])
        await ws.send_str('{"rate_hz": "fast"}')
        while (msg := json.loads((await ws.receive(timeout=10)).data))["type"] in ("sample", "calibration"):
            pass
        assert msg["type"] == "error" and "rate_hz" in msg["error"]
        await ws.send_str('{"rate_hz": 1000}')
        while (msg := json.loads((await ws.receive(timeout=10)).data))["type"] in ("sample", "calibration"):
            pass
        assert msg == {"type": "rate", "rate_hz": 200.0}


async def test_other_hosts_and_origins_are_refused(console):
    daemon, base = console
    await wait_console(base)
    port = base.rpartition(":")[2]
    async with aiohttp.ClientSession() as http:
        # DNS rebinding: a page at evil.example resolves its name to 127.0.0.1
        async with http.get(f"{base}/api/status", headers={"Host": f"evil.example:{port}"}) as r:
            assert r.status == 403 and "not this console" in (await r.json())["error"]
        async with http.get(f"{base}/", headers={"Host": f"evil.example:{port}"}) as r:
            assert r.status == 403
        # a cross-site form post and a cross-site WebSocket
        evil = {"Origin": "http://evil.example"}
        async with http.post(f"{base}/api/control/reload", headers=evil, data=b"{}") as r:
            assert r.status == 403 and "cross-site" in (await r.json())["error"]
        with pytest.raises(aiohttp.WSServerHandshakeError) as refused:
            await http.ws_connect(f"{base}/api/stream", headers=evil)
        assert refused.value.status == 403
        # the console's own origin, and localhost for 127.0.0.1, are fine
        async with http.post(f"{base}/api/control/gain", data=b'{"joint": "ring_pip", "gain": 1.1}',
                             headers={"Origin": f"http://localhost:{port}",
                                      "Host": f"localhost:{port}"}) as r:  # fmt: skip
            assert r.status == 200


async def test_with_a_token_every_api_request_needs_it(zenoh_endpoint):
    port = free_tcp_port()
    base = f"http://127.0.0.1:{port}"
    env = console_env(port, HANDEYED_CONSOLE_TOKEN=TOKEN)
    with DaemonProcess(zenoh_endpoint, "--emulate", env=env):
        good = {"Authorization": f"Bearer {TOKEN}"}
        await wait_console(base, good)
        async with aiohttp.ClientSession() as http:
            for headers in ({}, {"Authorization": "Bearer wrong-token-000000000"},
                            {"Authorization": f"Basic {TOKEN}"}):  # fmt: skip
                for method, path in (("GET", "/api/status"), ("GET", "/api/calibration"),
                                     ("POST", "/api/control/reload"), ("GET", "/api/camera")):  # fmt: skip
                    async with http.request(method, f"{base}{path}", headers=headers) as r:
                        assert r.status == 401, (path, headers)
            with pytest.raises(aiohttp.WSServerHandshakeError) as refused:
                await http.ws_connect(f"{base}/api/stream?token=wrong")
            assert refused.value.status == 401
            async with http.ws_connect(f"{base}/api/stream?token={TOKEN}") as ws:
                assert json.loads((await ws.receive(timeout=10)).data)["type"] == "hello"
            async with http.post(f"{base}/api/control/reload", headers=good) as r:
                assert r.status == 200
            async with http.get(f"{base}/") as r:  # the page itself holds nothing: it asks
                assert r.status == 200 and "token" in await r.text()


def test_a_console_open_to_the_network_without_a_token_is_refused(zenoh_endpoint):
    run = subprocess.run(
        [sys.executable, "-m", "handeyed", "run", "--emulate", "--listen", zenoh_endpoint],
        env={**console_env(8470), "HANDEYED_CONSOLE_LISTEN": "0.0.0.0:8470",
             "PATH": "/usr/bin:/bin"},
        capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert run.returncode == 2
    assert "console.token" in run.stderr and "0.0.0.0:8470" in run.stderr
    assert run.stderr.count("\n") <= 2  # one clear line, no traceback


async def test_a_console_port_in_use_leaves_the_glove_streaming(zenoh_endpoint):
    port = free_tcp_port()
    taken = await asyncio.start_server(lambda r, w: w.close(), "127.0.0.1", port)
    try:
        with DaemonProcess(zenoh_endpoint, "--emulate", env=console_env(port)) as daemon:
            session = client(zenoh_endpoint)
            try:
                status = wait_status(session, f"{PREFIX}/status",
                                     lambda s: s["link"] == "streaming" and s["frames"] > 20)  # fmt: skip
            finally:
                session.close()
            console = status["outputs"]["console"]
            assert console["listening"] is False
            assert f"127.0.0.1:{port}" in console["error"]
            code, err = daemon.stop()
            assert code == 0 and "console.listen" in err and "Traceback" not in err
    finally:
        taken.close()
        await taken.wait_closed()


async def test_the_console_answers_while_the_glove_is_awaited(zenoh_endpoint, tmp_path):
    port = free_tcp_port()
    base = f"http://127.0.0.1:{port}"
    missing = tmp_path / "ttyUSB-unplugged"
    with DaemonProcess(zenoh_endpoint, "--port", str(missing), env=console_env(port)) as daemon:
        deadline = time.monotonic() + 30
        async with aiohttp.ClientSession() as http:
            while True:
                try:
                    async with http.get(f"{base}/api/status") as r:
                        status = await r.json()
                        if status.get("waiting_for_glove"):
                            break
                except aiohttp.ClientConnectionError:
                    pass
                assert time.monotonic() < deadline, "the console never said it waits for the glove"
                await asyncio.sleep(0.1)
            assert status["state"] == "connecting" and str(missing) in status["waiting_for_glove"]
            for method, path in (("POST", "/api/control/reload"), ("GET", "/api/profiles"),
                                 ("POST", "/api/control/calibrate/start")):  # fmt: skip
                async with http.request(method, f"{base}{path}", data=b"{}") as r:
                    assert r.status == 409
                    assert "the glove has not answered yet" in (await r.json())["error"]
            async with http.ws_connect(f"{base}/api/stream") as ws:
                hello = json.loads((await ws.receive(timeout=10)).data)
                assert hello["type"] == "hello" and hello["sensors"] == []
        code, err = daemon.stop()
        assert code == 0 and "Traceback" not in err


async def test_clients_beyond_the_limit_are_turned_away_and_counted(console):
    from handeyed.console.stream import MAX_CLIENTS

    daemon, base = console
    await wait_console(base)
    async with aiohttp.ClientSession() as http:
        sockets = [await http.ws_connect(f"{base}/api/stream?rate_hz=1") for _ in range(MAX_CLIENTS)]
        try:
            with pytest.raises(aiohttp.WSServerHandshakeError) as refused:
                await http.ws_connect(f"{base}/api/stream")
            assert refused.value.status == 503
            async with http.get(f"{base}/api/status") as r:
                console_status = (await r.json())["outputs"]["console"]
            assert console_status["clients"] == MAX_CLIENTS and console_status["refused"] == 1
        finally:
            for ws in sockets:
                await ws.close()
        deadline = time.monotonic() + 10
        while True:  # the server lets go of each client once its socket has closed
            async with http.get(f"{base}/api/status") as r:
                if (await r.json())["outputs"]["console"]["clients"] == 0:
                    break
            assert time.monotonic() < deadline
            await asyncio.sleep(0.05)
        async with http.ws_connect(f"{base}/api/stream") as ws:  # room again
            assert json.loads((await ws.receive(timeout=10)).data)["type"] == "hello"


async def test_a_segments_animated_prompt_is_served_and_bad_requests_are_refused(console):
    import base64

    from handeyed.calibration.motion import budget_for, default_script
    from handeyed.calibration.prompts import ANIMATION_FPS, ANIMATION_SIZE

    daemon, base = console
    await wait_console(base)
    async with aiohttp.ClientSession() as http:
        # between sessions: the guided motion's segments, by name
        async with http.get(f"{base}/api/animation/curl-radial") as r:
            assert r.status == 200, await r.text()
            first = await r.json()
        assert {k: first[k] for k in ("segment", "view", "fps", "size")} == {
            "segment": "curl-radial", "view": "side_radial", "fps": ANIMATION_FPS,
            "size": list(ANIMATION_SIZE)}  # fmt: skip
        assert len(first["frames"]) == round(first["duration_s"] * ANIMATION_FPS) + 1
        frames = [base64.b64decode(f) for f in first["frames"]]
        assert all(f.startswith(b"\xff\xd8") for f in frames)  # JPEG
        assert frames[0] != frames[len(frames) // 2]  # the hand moves
        async with http.get(f"{base}/api/animation/curl-radial") as r:
            assert await r.json() == first  # rendered once, kept
        for path, words in (("nope", "unknown segment 'nope'"),
                            ("..%2F..%2Fetc%2Fpasswd", "unknown segment '../../etc/passwd'"),
                            ("curl-radial%23again", "unknown segment 'curl-radial#again'")):  # fmt: skip
            async with http.get(f"{base}/api/animation/{path}") as r:
                assert r.status == 404 and words in (await r.json())["error"], path
        # a video session's start: bad 'segments' are refused with the reason
        subject, n = {"subject": "val"}, len(default_script())
        many = f"'segments' must be 1..{n}"
        for body, words in (({"video": True, "segments": 0}, many),
                            ({"video": True, "segments": n + 1}, many),
                            ({"video": True, "segments": "two"}, many),
                            ({"video": True, "segments": True}, many),
                            ({"video": True, "segments": 1.5}, many),
                            ({"segments": 2}, "for a video session"),
                            ({"video": True, "fps": 5}, "unknown field(s): fps")):  # fmt: skip
            async with http.post(f"{base}/api/control/calibrate/start",
                                 json={**subject, **body}) as r:  # fmt: skip
                assert r.status == 409 and words in (await r.json())["error"], body
        async with http.post(f"{base}/api/control/calibrate/start",
                             json={**subject, "video": True, "segments": 2}) as r:  # fmt: skip
            assert r.status == 200
            started = await r.json()
        try:
            assert started["mode"] == "video"
            assert started["remaining"] == [s.name for s in default_script()[:2]]
            assert started["next_segment"]["prompt"] == default_script()[0].prompt
            # two segments of the nine: their share of the 60 s (the script's and its parts')
            assert started["used_s"] == 0 and started["budget_s"] == budget_for(default_script()[:2])
            assert 16.0 < started["budget_s"] < 60.0
            # a capture with a still pose's fields is refused, the session stays open
            async with http.post(f"{base}/api/control/calibrate/capture",
                                 json={"pose": "flat"}) as r:  # fmt: skip
                assert r.status == 409 and "unknown field(s): pose" in (await r.json())["error"]
            # the camera between segments: the next segment's view
            async with http.get(f"{base}/api/camera") as r:
                shot = await r.json()
                assert r.status == 200, shot
            assert shot["view"] == "side_radial" and shot["segment"] == "curl-radial"
        finally:
            async with http.post(f"{base}/api/control/calibrate/cancel", json={}) as r:
                assert r.status == 200
    status = await wait_console(base)
    assert status["state"] == "running" and status["calibration_mode"]["state"] == "idle"
