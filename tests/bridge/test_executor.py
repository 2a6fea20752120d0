"""BridgeExecutor end to end in twin-only mode: twin gate -> encrypted bridge -> nao_client -> twin."""

from __future__ import annotations

import time

import numpy as np
import pytest

from m2hri_edge.bridge.executor import BridgeExecutor
from m2hri_edge.bridge.local import spawn_local_client
from m2hri_edge.bridge.testing import lab_config
from m2hri_edge.execution.base import Executor
from m2hri_edge.execution.twin import TwinGate
from m2hri_edge.types import Action
from m2hri_wire.keys import load_approval_key

SPEAK = {"name": "speak", "params": {"text": "hello"}}


@pytest.fixture
def twin_only(tmp_path):
    cfg = lab_config(tmp_path, adapter="twin")
    handle = spawn_local_client(cfg, adapter="twin", ready_timeout_s=60)
    gate = TwinGate(handle.cfg, approval_key=load_approval_key(cfg.bridge.keys_dir))
    executor = BridgeExecutor(handle.cfg, mirror=gate.mirror)
    yield handle, executor, gate
    executor.close()
    gate.close()
    alive = handle.process.poll() is None
    code = handle.stop()
    assert code == 0 or not alive  # a clean SIGTERM exit, unless the test killed it


def test_plain_execute_refuses_without_the_twins_approval(twin_only):
    _, executor, _ = twin_only
    assert isinstance(executor, Executor)
    result = executor.execute("Agent0", Action("speak", {"text": "hi"}))
    assert not result.ok and result.reasons == ("approval_missing",)
    assert "execute_approved" in result.detail
    with pytest.raises(KeyError, match="unknown agent 'Nobody'; agents are Agent0, Agent1"):
        executor.execute_approved("Nobody", Action("speak", {"text": "hi"}), {"id": "x"})


def test_policy_runs_through_the_whole_chain_and_both_twins_agree(twin_only):
    handle, executor, gate = twin_only
    assert executor.wait_connected(10.0)
    policy = [
        Action("speak", {"text": "Hello, I am Agent0."}),
        Action("gesture", {"name": "wave"}),
        Action("head", {"yaw_rad": -0.4, "pitch_rad": 0.1, "duration_s": 1.0}),
        Action("walk_to", {"x_m": -0.3, "y_m": 0.0, "theta_rad": 0.2}),
    ]
    reviewed = gate.review("nao_a", policy)
    assert all(v.accepted for v, _ in reviewed)
    for action, (_, approval) in zip(policy, reviewed, strict=True):
        result = executor.execute_approved("Agent0", action, approval)
        assert result.ok, result.detail
        assert result.detail.startswith("twin ")
    # the controller's twin followed (mirror=gate.mirror), so review continues from the new pose
    assert gate.world.state("nao_a").pose[0] < -0.25
    # nao_client's twin camera sees exactly what the controller's twin predicts
    frame = executor.frame("Agent0")
    assert frame.shape == (240, 320, 3) and frame.dtype == np.uint8 and frame.std() > 5
    expected = gate.head_camera("nao_a")
    assert np.mean(np.abs(frame.astype(int) - expected.astype(int))) < 1.0


def test_rejected_action_gets_no_approval_and_never_reaches_nao_client(twin_only):
    _, executor, gate = twin_only
    bad = Action("head", {"yaw_rad": 1.9, "pitch_rad": 0.5, "duration_s": 1.0})
    ((verdict, approval),) = gate.review("nao_a", [bad])
    assert not verdict.accepted and approval is None
    result = executor.execute_approved("Agent0", bad, approval)
    assert not result.ok and result.reasons == ("approval_missing",)


def test_an_approval_is_bound_to_its_action(twin_only):
    _, executor, gate = twin_only
    ((_, approval),) = gate.review("nao_a", [Action("speak", {"text": "approved words"})])
    result = executor.execute_approved("Agent0", Action("speak", {"text": "other words"}), approval)
    assert not result.ok and result.reasons[0] == "approval_invalid"
    assert "action_changed" in result.detail


def test_timeout_when_nao_client_is_gone_is_bounded_and_reported(twin_only):
    handle, executor, gate = twin_only
    ((_, approval),) = gate.review("nao_b", [Action(**SPEAK)])
    handle.process.kill()
    handle.process.wait(5)
    t0 = time.monotonic()
    result = executor.execute_approved("Agent1", Action(**SPEAK), approval)
    elapsed = time.monotonic() - t0
    b = handle.cfg.bridge
    # (retries + 1) silent attempts for the command, then the same for the safety stop
    assert elapsed < 2 * (b.retries + 2) * b.timeout_ms / 1000 + 1.0
    assert not result.ok and result.reasons == ("bridge_timeout",)
    assert "allow-list" in result.detail


def test_open_bridge_executor_starts_the_local_twin_client_for_m2hri_run(tmp_path):
    from m2hri_edge.bridge.executor import bridge_approval_key, open_bridge_executor

    cfg = lab_config(tmp_path, adapter="twin", spawn_client=True)
    gate = TwinGate(cfg, approval_key=bridge_approval_key(cfg))
    lines: list[str] = []
    executor, close = open_bridge_executor(cfg, echo=lines.append, gate=gate)
    try:
        speak, nod = Action("speak", {"text": "Hi!"}), Action("gesture", {"name": "nod"})
        for action in (speak, nod):
            ((_, approval),) = gate.review("Agent1", [action])
            assert executor.execute_approved("Agent1", action, approval).ok
        assert lines == ["Agent1: Hi!", "  [Agent1 gesture(name='nod')]"]
    finally:
        close()
        gate.close()


def test_open_bridge_executor_fails_clearly_when_nothing_answers(tmp_path):
    from m2hri_edge.bridge.client import BridgeError
    from m2hri_edge.bridge.executor import open_bridge_executor

    cfg = lab_config(tmp_path, spawn_client=False, endpoint="tcp://127.0.0.1:1")
    with pytest.raises(BridgeError, match="did not answer within 1 s"):
        open_bridge_executor(cfg, connect_timeout_s=1.0)
