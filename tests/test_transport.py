"""The Zenoh transport on real loopback sessions: publish, queryables, liveliness, exposure."""

import asyncio
import json
import threading

import pytest
import zenoh
from conftest import zenoh_client_config
from daemon_harness import query

from handeyed.config import ZenohConfig
from handeyed.errors import ConfigError
from handeyed.transport import QueryRefused, ZenohTransport, build_zenoh_config, check_exposure


async def test_publish_query_liveliness(zenoh_endpoint):
    cfg = ZenohConfig(listen=(zenoh_endpoint,))
    transport = ZenohTransport(cfg, "right")
    transport.open()
    received: list[bytes] = []
    got = threading.Event()
    alive_events: list[str] = []

    def on_sample(sample):
        received.append(sample.payload.to_bytes())
        if len(received) >= 3:
            got.set()

    async def slow_handler(params, payload):
        await asyncio.sleep(0.01)  # the handler runs on the loop and may await
        if payload == b"bad":
            raise QueryRefused("bad payload")
        if payload == b"boom":
            raise RuntimeError("bug")
        return {"params": params, "payload": payload.decode()}

    transport.declare_queryable("control/echo", slow_handler)
    with zenoh.open(zenoh_client_config(zenoh_endpoint)) as client:
        client.declare_subscriber("handeyed/right/joints", on_sample)
        client.liveliness().declare_subscriber(
            "handeyed/right/alive", lambda s: alive_events.append(str(s.kind)), history=True
        )
        await asyncio.sleep(0.3)
        for i in range(50):
            transport.publish_joints(json.dumps({"seq": i}).encode())
            await asyncio.sleep(0.005)
            if got.is_set():
                break
        assert got.wait(5.0)
        assert json.loads(received[-1])["seq"] >= 2

        ok = await asyncio.to_thread(query, client, "handeyed/right/control/echo?x=1", b"hi")
        assert ok == [("ok", {"params": "x=1", "payload": "hi"})]
        refused = await asyncio.to_thread(query, client, "handeyed/right/control/echo", b"bad")
        assert refused == [("err", {"error": "bad payload"})]
        crashed = await asyncio.to_thread(query, client, "handeyed/right/control/echo", b"boom")
        assert crashed[0][0] == "err" and "internal error" in crashed[0][1]["error"]
        assert transport.query_errors == 2

        transport.set_alive(True)
        transport.set_alive(True)  # idempotent
        await asyncio.sleep(0.3)
        tokens = await asyncio.to_thread(
            lambda: [str(r.ok.key_expr) for r in client.liveliness().get("handeyed/right/alive", timeout=2)]
        )
        assert tokens == ["handeyed/right/alive"]
        transport.set_alive(False)
        await asyncio.sleep(0.3)
        assert "SampleKind.PUT" in alive_events[0] and "DELETE" in alive_events[-1]
    await transport.close()
    await transport.close()  # twice is fine


def test_exposure_refused_without_security():
    cfg = ZenohConfig(listen=("tcp/0.0.0.0:7447",))
    with pytest.raises(ConfigError, match="non-loopback"):
        check_exposure(cfg, build_zenoh_config(cfg), control_enabled=True)
    check_exposure(cfg, build_zenoh_config(cfg), control_enabled=False)  # no control: fine
    opted = ZenohConfig(listen=("tcp/0.0.0.0:7447",), allow_remote_control=True)
    check_exposure(opted, build_zenoh_config(opted), control_enabled=True)


def test_exposure_allowed_with_access_control(tmp_path):
    path = tmp_path / "zenoh.json5"
    path.write_text('{ mode: "peer", listen: { endpoints: ["tcp/0.0.0.0:7447"] },'
                    ' access_control: { enabled: true, default_permission: "deny" } }')
    cfg = ZenohConfig(config_file=str(path))
    conf = build_zenoh_config(cfg)
    check_exposure(cfg, conf, control_enabled=True)


def test_bad_native_config_names_the_file(tmp_path):
    path = tmp_path / "zenoh.json5"
    path.write_text("{ mode: ")
    with pytest.raises(ConfigError, match="zenoh.json5"):
        build_zenoh_config(ZenohConfig(config_file=str(path)))
