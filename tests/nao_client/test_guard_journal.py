"""The guard (approval + re-validation on nao_client's own twin model), the journal, the twin adapter."""

from __future__ import annotations

import threading

import pytest

from m2hri_edge.bridge.testing import approve, lab_config
from m2hri_wire.keys import load_approval_key
from nao_client.adapters.base import AdapterError
from nao_client.adapters.twin_adapter import TwinAdapter, TwinRoom
from nao_client.guard import Guard
from nao_client.journal import Journal
from nao_client.testing import wait_for

SIT = {"name": "posture", "params": {"name": "Sit"}}
WAVE = {"name": "gesture", "params": {"name": "wave"}}


@pytest.fixture
def cfg(tmp_path):
    return lab_config(tmp_path)


@pytest.fixture
def guard(cfg):
    g = Guard.from_config(cfg, ["nao_a", "nao_b"], load_approval_key(cfg.bridge.keys_dir))
    yield g
    g.close()


def test_guard_accepts_only_the_exact_approved_action(cfg, guard):
    assert guard.check_approval("nao_a", WAVE, approve(cfg, "nao_a", WAVE)) is None
    assert guard.check_approval("nao_a", WAVE, None).code == "approval_missing"
    refusal = guard.check_approval(
        "nao_a", {"name": "gesture", "params": {"name": "bow"}}, approve(cfg, "nao_a", WAVE)
    )
    assert refusal.code == "approval_invalid" and refusal.reasons == ("action_changed",)
    wrong_key = Guard(b"x" * 32, guard._world)
    assert wrong_key.check_approval("nao_a", WAVE, approve(cfg, "nao_a", WAVE)).reasons == ("bad_mac",)


def test_guard_model_advances_only_on_commit(guard):
    # sitting, then a standing-only gesture: refused once the model knows the robot sat down
    assert guard.validate("nao_a", SIT) is None
    assert guard.validate("nao_a", WAVE) is None  # not committed yet: still standing
    guard.validate("nao_a", SIT)
    guard.commit("nao_a")
    refusal = guard.validate("nao_a", WAVE)
    assert refusal is not None and refusal.reasons == ("wrong_posture",)
    assert guard.validate("nao_b", WAVE) is None  # the other robot still stands


def test_journal_survives_a_restart_and_stays_bounded(tmp_path):
    path = tmp_path / "journal.log"
    j = Journal(path, capacity=10)
    j.started("a")
    j.started("b")
    j.ended("b", True)
    for i in range(50):
        j.started(f"x{i}")
        j.ended(f"x{i}", False)
    j.started("running")
    j.close()
    with path.open("a") as f:
        f.write("end runn")  # a write cut off by a kill
    again = Journal(path, capacity=10)
    assert again.status("running") == "started"
    assert again.status("x49") == "fail"
    assert again.status("a") is None  # pushed out by newer ids
    assert len(path.read_text().splitlines()) <= 10
    again.close()


def test_twin_adapter_stop_leaves_the_twin_mid_motion(tmp_path):
    cfg = lab_config(tmp_path, twin_time_scale=1.0)
    room = TwinRoom.shared(cfg)
    a = TwinAdapter("nao_a", room)
    try:
        start = room.world.state("nao_a").pose
        walk = {"name": "walk_to", "params": {"x_m": -1.0, "y_m": 0.0, "theta_rad": 0.0}}
        errors: list = []
        t = threading.Thread(target=lambda: _run(a, walk, errors))
        t.start()
        assert wait_for(lambda: room.world.state("nao_a").pose != start, 5)
        a.stop()
        t.join(5)
        assert errors and "stopped" in str(errors[0])
        x = room.world.state("nao_a").pose[0]
        assert start[0] - 1.0 < x < start[0]  # part of the way, as a stopped robot would be
        with pytest.raises(AdapterError, match="top camera only"):
            a.frame("bottom")
        frame = a.frame("top")
        assert (frame.width, frame.height) == (320, 240)
    finally:
        a.close()


def _run(adapter, action, errors) -> None:
    try:
        adapter.perform(action)
    except AdapterError as exc:
        errors.append(exc)


def test_nao_client_imports_without_the_llm_stack():
    import subprocess
    import sys

    from nao_client.testing import child_env

    code = (
        "import sys, nao_client.app, nao_client.server, nao_client.adapters.twin_adapter, "
        "m2hri_edge.bridge.executor, m2hri_edge.bridge.local, m2hri_edge.execution.twin\n"
        "heavy = [m for m in ('torch', 'llama_cpp', 'sentence_transformers', "
        "'faiss', 'transformers') if m in sys.modules]\n"
        "print(heavy)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, timeout=60, env=child_env()
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_served_robots_come_from_the_flag_then_the_config(cfg):
    from m2hri_edge.config import ConfigError
    from nao_client.app import served_robots

    assert served_robots(cfg) == ["nao_a", "nao_b"]
    assert served_robots(cfg, ["nao_b"]) == ["nao_b"]
    assert served_robots(cfg.with_overrides(bridge={"robots": ("nao_a",)})) == ["nao_a"]
    with pytest.raises(ConfigError, match="bridge.robots: unknown robot 'nao_z'; robots are nao_a, nao_b"):
        served_robots(cfg, ["nao_z"])
