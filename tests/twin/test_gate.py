"""TwinGate and TwinExecutor: the twin in the loop, built from the app config."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from m2hri_edge.config import config_from_dict, load_config
from m2hri_edge.execution.base import Executor
from m2hri_edge.execution.twin import TwinExecutor, TwinGate
from m2hri_edge.types import Action
from twin.approval import ApprovalError, verify

TRAITS = {"openness": 3, "conscientiousness": 3, "extraversion": 3, "agreeableness": 3, "neuroticism": 3}
CFG = config_from_dict(
    {
        "twin": {"room_m": [4.0, 4.0], "user_pose": [1.2, 0.0, 3.14159]},
        "agents": [
            {"name": "Nova", "robot_id": "nao_a", "pose": [0.0, 0.5, 0.0], "personality": TRAITS},
            {"name": "Orion", "robot_id": "nao_b", "pose": [0.0, -0.5, 0.0], "personality": TRAITS},
        ],
    }
)
KEY = b"k" * 32


@pytest.fixture
def gate() -> TwinGate:
    g = TwinGate(CFG, approval_key=KEY)
    yield g
    g.close()


def test_the_world_is_built_from_the_config(gate: TwinGate) -> None:
    assert gate.world.room_m == (4.0, 4.0)
    assert gate.world.state("nao_a").pose == pytest.approx((0.0, 0.5, 0.0))
    assert gate.world.state("nao_b").posture == "StandInit"
    assert gate.world.user.pose == pytest.approx((1.2, 0.0, 3.14159))
    assert gate.robot_id("Orion") == "nao_b"


def test_review_checks_each_action_from_the_state_the_previous_one_leaves(gate: TwinGate) -> None:
    actions = [
        Action("speak", {"text": "Let me sit down."}),
        Action("posture", {"name": "Sit"}),
        Action("gesture", {"name": "wave"}),  # needs a standing robot: the robot will be sitting
        Action("gesture", {"name": "nod"}),  # fine while sitting
        Action("walk_to", {"x_m": 0.3, "y_m": 0.0, "theta_rad": 0.0}),
    ]
    results = gate.review("Nova", actions)
    assert [v.accepted for v, _ in results] == [True, True, False, True, False]
    assert results[2][0].reasons == ("wrong_posture",) and results[2][1] is None
    assert results[4][0].reasons == ("wrong_posture",)
    # reviewing changes nothing in the twin
    assert gate.world.state("nao_a").posture == "StandInit"
    for (verdict, approval), action in zip(results, actions, strict=True):
        if verdict.accepted:
            verify(approval, "nao_a", action.to_dict(), key=KEY)
            with pytest.raises(ApprovalError):
                verify(approval, "nao_b", action.to_dict(), key=KEY)


def test_review_rejects_walking_into_the_other_robot_and_out_of_the_room(gate: TwinGate) -> None:
    into_b = {"name": "walk_to", "params": {"x_m": 0.0, "y_m": -1.0, "theta_rad": 0.0}}
    out = {"name": "walk_to", "params": {"x_m": -1.9, "y_m": 0.0, "theta_rad": 0.0}}
    (v1, a1), (v2, a2) = gate.review("nao_a", [into_b, out])
    assert v1.reasons == ("collision_robot",) and a1 is None
    assert v2.reasons == ("out_of_room",) and a2 is None


def test_review_reports_bad_input_without_raising(gate: TwinGate) -> None:
    ((verdict, approval),) = gate.review("Nova", [42])  # type: ignore[list-item]
    assert verdict.reasons == ("bad_params",) and approval is None
    with pytest.raises(KeyError, match="Nova"):
        gate.review("Zed", [])


def test_executor_mirrors_what_it_runs_and_refuses_what_the_twin_rejects(gate: TwinGate) -> None:
    ex = TwinExecutor(gate)
    assert isinstance(ex, Executor)
    ok = ex.execute("Orion", Action("walk_to", {"x_m": -0.5, "y_m": 0.0, "theta_rad": 0.0}))
    assert ok.ok and ok.duration_s == pytest.approx(5.0)
    assert gate.world.state("nao_b").pose == pytest.approx((-0.5, -0.5, 0.0))
    bad = ex.execute("Orion", Action("head", {"yaw_rad": 1.8, "pitch_rad": 0.5, "duration_s": 1.0}))
    assert not bad.ok and bad.reasons == ("head_coupling",)
    assert ex.execute("Nobody", Action("speak", {"text": "hi"})).reasons == ("bad_params",)
    ex.stop()
    assert ex.stops == 1
    assert ex.states()["nao_b"]["pose"] == pytest.approx([-0.5, -0.5, 0.0])


def test_head_camera_frames_for_perception(gate: TwinGate) -> None:
    frame = TwinExecutor(gate).head_camera("Nova", 160, 120)
    assert frame.shape == (120, 160, 3) and frame.dtype == np.uint8 and frame.std() > 5


def test_the_shipped_twin_ci_config_builds_a_gate() -> None:
    cfg = load_config(Path(__file__).resolve().parents[2] / "configs" / "twin-ci.toml")
    with TwinGate(cfg) as g:
        assert set(g.world.robot_ids) == {a.robot_id for a in cfg.agents}
        ((v, approval),) = g.review(cfg.agents[0].name, [Action("gesture", {"name": "wave"})])
        assert v.accepted and approval is not None


def test_commit_advances_the_twin_to_what_the_robot_just_did(gate: TwinGate) -> None:
    ((sit, _), (wave, _)) = gate.review(
        "Nova", [Action("posture", {"name": "Sit"}), Action("speak", {"text": "hi"})]
    )
    gate.commit("Nova", sit)
    assert gate.world.state("nao_a").posture == "Sit"
    ((again, _),) = gate.review("Nova", [Action("gesture", {"name": "wave"})])
    assert again.reasons == ("wrong_posture",)
    with pytest.raises(ValueError, match="accepted"):
        gate.commit("Nova", again)
    with pytest.raises(ValueError, match="nao_a"):
        gate.commit("Orion", sit)
