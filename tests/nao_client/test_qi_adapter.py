"""The real NAOqi adapter over the real NAOqi protocol, against stand-in services on loopback."""

from __future__ import annotations

import threading
import time

import pytest

pytest.importorskip("qi", reason="the qi adapter needs `pip install qi==3.1.5` (the nao extra)")

from m2hri_edge.bridge.client import BridgeClient  # noqa: E402
from m2hri_edge.bridge.testing import approve, lab_config  # noqa: E402
from m2hri_wire.keys import load_approval_key  # noqa: E402
from m2hri_wire.security import KeySettings  # noqa: E402
from nao_client.adapters.base import AdapterError  # noqa: E402
from nao_client.adapters.qi_adapter import QiAdapter  # noqa: E402
from nao_client.guard import Guard  # noqa: E402
from nao_client.server import NaoClientServer, ServerSettings  # noqa: E402
from nao_client.testing import FakeNaoqi, wait_for  # noqa: E402
from twin.library import load_behaviours  # noqa: E402


@pytest.fixture
def naoqi():
    fake = FakeNaoqi()
    yield fake
    fake.close()


@pytest.fixture
def adapter(naoqi):
    a = QiAdapter("nao_a", naoqi.url, timeout_s=5.0, event_period_s=0.05)
    yield a
    a.close()


def test_each_library_action_becomes_the_documented_naoqi_call(adapter, naoqi):
    adapter.perform({"name": "speak", "params": {"text": "Hello there"}})
    adapter.perform({"name": "posture", "params": {"name": "Sit"}})
    adapter.perform({"name": "head", "params": {"yaw_rad": 0.4, "pitch_rad": -0.1, "duration_s": 1.5}})
    adapter.perform({"name": "walk_to", "params": {"x_m": 0.3, "y_m": -0.1, "theta_rad": 0.5}})
    adapter.perform({"name": "turn", "params": {"angle_rad": -0.7}})
    assert naoqi.calls_to("ALTextToSpeech.say")[0][2] == "Hello there"
    assert naoqi.calls_to("ALRobotPosture.goToPosture")[0][2] == "Sit"
    head = naoqi.calls_to("ALMotion.angleInterpolation")[0]
    assert head[2:] == (["HeadYaw", "HeadPitch"], [0.4, -0.1], [1.5, 1.5], True)
    moves = [c[2:] for c in naoqi.calls_to("ALMotion.moveTo")]
    assert moves == [(0.3, -0.1, 0.5), (0.0, 0.0, -0.7)]


def test_gesture_plays_the_keyframes_the_twin_resolves(naoqi):
    import numpy as np

    from twin.limits import default_limits
    from twin.trajectory import gesture_trajectory, to_vector

    start = dict(load_behaviours().postures["StandInit"].joints)
    a = QiAdapter("nao_a", naoqi.url, joint_state=lambda: start)
    try:
        a.perform({"name": "gesture", "params": {"name": "wave"}})
    finally:
        a.close()
    names, angles, times, absolute = naoqi.calls_to("ALMotion.angleInterpolation")[0][2:]
    wave = load_behaviours().gestures["wave"]
    assert set(names) == set(wave.joints) and absolute is True
    limits = default_limits()
    speed = np.array([limits.joint_velocity[j] * limits.velocity_scale for j in limits.joint_names])
    traj = gesture_trajectory(wave, to_vector(start), approach_speed=speed)
    assert times[0] == pytest.approx(list(traj.times[1:]))
    i = list(limits.joint_names).index(names[0])
    assert angles[0] == pytest.approx(list(traj.q[1:, i]))


def test_stop_interrupts_a_walk_and_silences_speech(naoqi):
    naoqi.motion_s = 5.0
    a = QiAdapter("nao_a", naoqi.url)
    try:
        threading.Timer(0.2, a.stop).start()
        t0 = time.monotonic()
        with pytest.raises(AdapterError, match="interrupted"):
            a.perform({"name": "walk_to", "params": {"x_m": 0.5, "y_m": 0.0, "theta_rad": 0.0}})
        assert time.monotonic() - t0 < 1.5
    finally:
        a.close()
    assert {"ALMotion.stopMove", "ALMotion.killAll", "ALTextToSpeech.stopAll"} <= set(naoqi.names())


def test_camera_frame_and_events(adapter, naoqi):
    frame = adapter.frame("top")
    assert (frame.width, frame.height) == naoqi.image_size
    assert frame.rgb[:3] == bytes([naoqi.image_value, 0, 255])
    sub = naoqi.calls_to("ALVideoDevice.subscribeCamera")[0]
    assert sub[3:] == (0, 1, 11)  # top camera, 320x240, RGB
    adapter.frame("top")
    assert len(naoqi.calls_to("ALVideoDevice.subscribeCamera")) == 1  # subscribed once
    naoqi.memory["robotHasFallen"] = 1.0
    naoqi.memory["MiddleTactilTouched"] = 1.0
    got: list = []
    assert wait_for(lambda: got.extend(adapter.poll_events()) or {"fall", "touch"} <= {e.kind for e in got})
    assert any(e.kind == "battery" and e.data["charge"] == pytest.approx(0.9) for e in got)


def test_unreachable_naoqi_and_missing_services_fail_clearly(naoqi):
    with pytest.raises(AdapterError, match="cannot reach NAOqi of nao_a"):
        QiAdapter("nao_a", "tcp://127.0.0.1:1", timeout_s=2.0)
    # a port that accepts but never speaks NAOqi (a wrong address): bounded by the timeout
    import socket

    with socket.socket() as silent:
        silent.bind(("127.0.0.1", 0))
        silent.listen(1)
        t0 = time.monotonic()
        with pytest.raises(AdapterError, match="no answer in 0.5 s"):
            QiAdapter("nao_a", f"tcp://127.0.0.1:{silent.getsockname()[1]}", timeout_s=0.5)
        assert time.monotonic() - t0 < 3.0
    partial = FakeNaoqi(services=("ALTextToSpeech",))
    try:
        with pytest.raises(AdapterError, match="lacks a service"):
            QiAdapter("nao_a", partial.url, timeout_s=2.0)
    finally:
        partial.close()


def test_nao_client_drives_naoqi_end_to_end_and_the_watchdog_stops_it(tmp_path):
    cfg = lab_config(tmp_path, robots=("nao_a",), watchdog_ms=400)
    fake = FakeNaoqi(motion_s=10.0)
    guard = Guard.from_config(cfg, ["nao_a"], load_approval_key(cfg.bridge.keys_dir))
    adapter = QiAdapter("nao_a", fake.url, joint_state=lambda: guard.joints("nao_a"))
    server = NaoClientServer(ServerSettings.from_config(cfg.bridge), {"nao_a": adapter}, guard).start()
    client = BridgeClient(
        server.endpoint, KeySettings.from_config(cfg.bridge), timeout_ms=300, heartbeat_ms=100
    )
    try:
        speak = {"name": "speak", "params": {"text": "Hi from the bridge"}}
        assert client.command("nao_a", [(speak, approve(cfg, "nao_a", speak))], ttl_s=5.0).type == "done"
        assert fake.calls_to("ALTextToSpeech.say")[0][2] == "Hi from the bridge"
        walk = {"name": "walk_to", "params": {"x_m": -0.5, "y_m": 0.0, "theta_rad": 0.0}}
        out: dict = {}

        def walk_and_wait() -> None:
            try:
                out["reply"] = client.command("nao_a", [(walk, approve(cfg, "nao_a", walk))], ttl_s=5.0)
            except Exception as exc:  # noqa: BLE001 - closing the client ends the wait on purpose
                out["error"] = exc

        t = threading.Thread(target=walk_and_wait)
        t.start()
        assert wait_for(lambda: bool(fake.calls_to("ALMotion.moveTo")))
        client.close()  # the controller goes silent mid-walk
        assert wait_for(lambda: bool(fake.calls_to("ALMotion.stopMove")), 3.0)
        stopped_after = fake.calls_to("ALMotion.stopMove")[0][0] - fake.calls_to("ALMotion.moveTo")[0][0]
        assert stopped_after < 0.4 + 0.5
        t.join(5)
        assert "closed while waiting" in str(out["error"])
    finally:
        client.close()
        server.close()
        adapter.close()
        guard.close()
        fake.close()


def test_sigterm_with_the_qi_adapter_stops_the_robot_and_exits_within_two_seconds(tmp_path):
    import dataclasses
    import signal

    from m2hri_edge.bridge.local import spawn_local_client

    fake = FakeNaoqi(motion_s=30.0)
    cfg = lab_config(tmp_path, robots=("nao_a",))
    agents = tuple(dataclasses.replace(a, address=fake.url) for a in cfg.agents)
    cfg = dataclasses.replace(cfg, agents=agents)
    handle = spawn_local_client(cfg, adapter="qi", ready_timeout_s=60)
    client = BridgeClient(
        handle.endpoint, KeySettings.from_config(cfg.bridge), timeout_ms=300, heartbeat_ms=100
    )
    try:
        walk = {"name": "walk_to", "params": {"x_m": -0.5, "y_m": 0.0, "theta_rad": 0.0}}
        threading.Thread(
            target=_quietly,
            args=(client.command, "nao_a", [(walk, approve(cfg, "nao_a", walk))]),
            kwargs={"ttl_s": 5.0},
            daemon=True,
        ).start()
        assert wait_for(lambda: bool(fake.calls_to("ALMotion.moveTo")), 10)
        t0 = time.monotonic()
        handle.process.send_signal(signal.SIGTERM)
        code = handle.process.wait(5)
        assert code == 0 and time.monotonic() - t0 < 2.0
        assert fake.calls_to("ALMotion.stopMove") and fake.calls_to("ALTextToSpeech.stopAll")
    finally:
        client.close()
        handle.stop()
        fake.close()


def _quietly(fn, *args, **kw):
    try:
        fn(*args, **kw)
    except Exception:  # noqa: BLE001 - nao_client goes away on purpose
        pass
