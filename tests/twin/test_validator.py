"""The validator on the real NAO model: the whole library
passes, hand-made bad moves fail for the right reason."""

from __future__ import annotations

import dataclasses
import math
from types import MappingProxyType

import pytest

from twin.library import Behaviours, Gesture, Keyframe, load_behaviours
from twin.limits import Limits
from twin.state import RobotState
from twin.validator import validate, validate_gesture
from twin.world import World

# the layout of the conftest's world fixture
POSE_A = (0.0, 0.4, 0.0)
POSE_B = (0.0, -0.4, 0.0)

LIB = load_behaviours()


def act(action_name: str, **params: object) -> dict:
    return {"name": action_name, "params": params}


def hand_made(name: str, *frames: tuple[float, dict[str, float]], rest_at: float | None = None) -> Gesture:
    keyframes = [Keyframe(t, MappingProxyType(j)) for t, j in frames]
    if rest_at is not None:
        keyframes.append(Keyframe(rest_at, MappingProxyType({}), rest=True))
    return Gesture(name, "hand-made test gesture", tuple(keyframes))


def test_library_has_at_least_twelve_gestures_and_the_standard_postures(lib: Behaviours) -> None:
    assert len(lib.gestures) >= 12
    for name in ("wave", "nod", "shake_head", "shrug", "bow", "open_arms", "think", "celebrate", "beckon"):
        assert name in lib.gestures
    assert {"Stand", "StandInit", "StandZero", "Crouch", "Sit", "SitRelax"} <= set(lib.postures)


@pytest.mark.parametrize("posture", ["StandInit", "Stand"])
@pytest.mark.parametrize("gesture", sorted(LIB.gestures))
def test_every_gesture_validates_on_a_standing_robot(
    gesture: str, posture: str, world: World, limits: Limits, lib: Behaviours
) -> None:
    state = RobotState.in_posture("nao-a", lib, posture, POSE_A)
    verdict = validate(act("gesture", name=gesture), state, limits, world)
    assert verdict.accepted, verdict.detail
    assert verdict.duration_s == pytest.approx(lib.gestures[gesture].duration_s, abs=1e-9)
    # a gesture that rests at the end leaves the robot where it started
    if lib.gestures[gesture].keyframes[-1].rest:
        assert dict(verdict.end_state.joints) == pytest.approx(dict(state.joints))


@pytest.mark.parametrize("goal", sorted(LIB.postures))
@pytest.mark.parametrize("start", sorted(LIB.postures))
def test_every_posture_transition_is_accepted(
    start: str, goal: str, world: World, limits: Limits, lib: Behaviours
) -> None:
    state = RobotState.in_posture("nao-a", lib, start, POSE_A)
    verdict = validate(act("posture", name=goal), state, limits, world)
    assert verdict.accepted, verdict.detail
    assert verdict.end_state.posture == goal
    assert dict(verdict.end_state.joints) == pytest.approx(dict(lib.postures[goal].joints))


def test_head_only_gestures_work_while_sitting(world: World, limits: Limits, lib: Behaviours) -> None:
    sitting = RobotState.in_posture("nao-a", lib, "Sit", POSE_A)
    assert validate(act("gesture", name="nod"), sitting, limits, world).accepted
    verdict = validate(act("gesture", name="wave"), sitting, limits, world)
    assert verdict.reasons == ("wrong_posture",)


# -- hand-made bad trajectories -------------------------------------------------------------------


def test_beyond_a_joint_limit_is_rejected(world: World, limits: Limits, standing: RobotState) -> None:
    g = hand_made("too_far", (1.5, {"RShoulderPitch": 2.4}), rest_at=3.0)
    verdict = validate_gesture(g, standing, limits, world)
    assert not verdict.accepted
    assert "joint_limit" in verdict.reasons
    assert "RShoulderPitch" in verdict.detail


def test_the_hip_yaw_pitch_joints_move_together(world: World, limits: Limits, standing: RobotState) -> None:
    g = hand_made("split_hips", (1.5, {"LHipYawPitch": -0.3}), rest_at=3.0)
    verdict = validate_gesture(g, standing, limits, world)
    assert "joint_limit" in verdict.reasons and "one motor" in verdict.detail


def test_an_arm_through_the_torso_is_a_self_collision(
    world: World, limits: Limits, standing: RobotState
) -> None:
    # arm hanging down and rolled fully inwards: the hand passes through the hip and the torso
    g = hand_made(
        "through_torso",
        (1.5, {"LShoulderPitch": 1.5, "LShoulderRoll": -0.31, "LElbowRoll": -0.05}),
        rest_at=3.0,
    )
    verdict = validate_gesture(g, standing, limits, world)
    assert verdict.reasons == ("self_collision",)
    assert "torso" in verdict.detail or "Thigh" in verdict.detail


def test_head_pitch_not_allowed_at_that_yaw(world: World, limits: Limits, standing: RobotState) -> None:
    # looking fully down is fine straight ahead but not with the head turned to the shoulder
    assert validate(act("head", yaw_rad=0.0, pitch_rad=0.5, duration_s=1.5), standing, limits, world).accepted
    verdict = validate(act("head", yaw_rad=1.6, pitch_rad=0.5, duration_s=1.5), standing, limits, world)
    assert verdict.reasons == ("head_coupling",)


def test_head_coupling_is_checked_along_the_path(world: World, limits: Limits, standing: RobotState) -> None:
    # an allowed sweep across the front, then one that looks up too far with the head turned fully left
    g = hand_made(
        "sweep", (1.0, {"HeadYaw": -1.0, "HeadPitch": -0.3}), (2.5, {"HeadYaw": 0.0, "HeadPitch": -0.6})
    )
    state = standing.with_joints({"HeadYaw": 1.2, "HeadPitch": -0.3})
    assert validate_gesture(g, state, limits, world).accepted
    bad = hand_made("sweep_low", (1.0, {"HeadYaw": -2.0, "HeadPitch": -0.6}))
    assert "head_coupling" in validate_gesture(bad, standing, limits, world).reasons


def test_too_fast_is_a_velocity_limit(world: World, limits: Limits, standing: RobotState) -> None:
    verdict = validate(act("head", yaw_rad=2.0, pitch_rad=-0.3, duration_s=0.2), standing, limits, world)
    assert verdict.reasons == ("velocity_limit",)
    assert validate(
        act("head", yaw_rad=2.0, pitch_rad=-0.3, duration_s=1.5), standing, limits, world
    ).accepted


def test_leaning_too_far_tips_the_robot(world: World, limits: Limits, lib: Behaviours) -> None:
    straight = RobotState.in_posture("nao-a", lib, "StandZero", POSE_A)
    g = hand_made(
        "topple", (2.0, {"LHipPitch": -1.3, "RHipPitch": -1.3, "LShoulderPitch": 0.0, "RShoulderPitch": 0.0})
    )
    verdict = validate_gesture(g, straight, limits, world)
    assert "balance" in verdict.reasons


def test_lifting_one_foot_is_not_static_balance(world: World, limits: Limits, standing: RobotState) -> None:
    g = hand_made("kick", (1.5, {"RHipPitch": -0.9, "RKneePitch": 0.4}), rest_at=3.0)
    verdict = validate_gesture(g, standing, limits, world)
    assert "balance" in verdict.reasons
    assert "flat" in verdict.detail


# -- locomotion -------------------------------------------------------------------------------------


def test_walking_in_the_open_is_accepted_and_moves_the_pose(
    world: World, limits: Limits, standing: RobotState
) -> None:
    verdict = validate(act("walk_to", x_m=-0.5, y_m=0.5, theta_rad=0.5), standing, limits, world)
    assert verdict.accepted, verdict.detail
    assert verdict.end_state.pose == pytest.approx((-0.5, 0.9, 0.5))
    assert verdict.duration_s == pytest.approx(math.hypot(0.5, 0.5) / 0.1 + 0.5 / 0.5)


def test_walking_is_relative_to_the_robot_heading(world: World, limits: Limits, lib: Behaviours) -> None:
    facing_left = RobotState.in_posture("nao-a", lib, "StandInit", (0.0, 0.4, math.pi / 2))
    verdict = validate(act("walk_to", x_m=0.5, y_m=0.0), facing_left, limits, world)
    assert verdict.end_state.pose[:2] == pytest.approx((0.0, 0.9))


def test_walking_into_the_other_robot_is_rejected(world: World, limits: Limits, standing: RobotState) -> None:
    # robot B stands 0.8 m to A's right
    verdict = validate(act("walk_to", x_m=0.0, y_m=-0.8), standing, limits, world)
    assert verdict.reasons == ("collision_robot",)
    assert "nao-b" in verdict.detail


def test_walking_into_the_user_is_rejected(world: World, limits: Limits, lib: Behaviours) -> None:
    centre = RobotState.in_posture("nao-c", lib, "StandInit", (0.0, 1.2, 0.0))
    verdict = validate(act("walk_to", x_m=1.2, y_m=-1.2), centre, limits, world)
    assert "collision_user" in verdict.reasons


def test_walking_out_of_the_room_is_rejected(world: World, limits: Limits, standing: RobotState) -> None:
    turned = standing.with_pose((-2.0, 0.4, math.pi))
    verdict = validate(act("walk_to", x_m=1.0, y_m=0.0), turned, limits, world)
    assert verdict.reasons == ("out_of_room",)


def test_walking_further_than_one_command_allows(world: World, limits: Limits, standing: RobotState) -> None:
    verdict = validate(act("walk_to", x_m=-1.8, y_m=1.8), standing, limits, world)
    assert "walk_limit" in verdict.reasons
    assert validate(act("walk_to", x_m=5.0, y_m=0.0), standing, limits, world).reasons == ("walk_limit",)


def test_moving_away_from_a_too_close_robot_is_allowed(world: World, limits: Limits, lib: Behaviours) -> None:
    close = RobotState.in_posture("nao-a", lib, "StandInit", (0.0, -0.1, 0.0))
    assert validate(act("walk_to", x_m=0.0, y_m=0.6), close, limits, world).accepted
    assert "collision_robot" in validate(act("walk_to", x_m=0.0, y_m=-0.1), close, limits, world).reasons


def test_no_walking_while_sitting_or_with_the_weight_forward(
    world: World, limits: Limits, lib: Behaviours
) -> None:
    sitting = RobotState.in_posture("nao-a", lib, "Sit", POSE_A)
    assert validate(act("walk_to", x_m=0.3, y_m=0.0), sitting, limits, world).reasons == ("wrong_posture",)
    assert validate(act("turn", angle_rad=1.0), sitting, limits, world).reasons == ("wrong_posture",)
    standing = RobotState.in_posture("nao-a", lib, "StandInit", POSE_A)
    leaning = standing.with_joints(
        {"LHipPitch": -0.95, "RHipPitch": -0.95, "LShoulderPitch": 0.0, "RShoulderPitch": 0.0}
    )
    verdict = validate(act("walk_to", x_m=0.3, y_m=0.0), leaning, limits, world)
    assert verdict.reasons == ("balance",)


def test_turning_in_place(world: World, limits: Limits, standing: RobotState) -> None:
    verdict = validate(act("turn", angle_rad=-1.0), standing, limits, world)
    assert verdict.accepted
    assert verdict.end_state.pose == pytest.approx((0.0, 0.4, -1.0))
    assert validate(act("turn", angle_rad=4.0), standing, limits, world).reasons == ("walk_limit",)


# -- malformed actions --------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("action", "reason"),
    [
        (act("head", yaw_rad=float("nan"), pitch_rad=0.0), "not_finite"),
        (act("head", yaw_rad=0.0, pitch_rad=float("inf")), "not_finite"),
        (act("walk_to", x_m=float("-inf"), y_m=0.0), "not_finite"),
        (act("turn", angle_rad=True), "bad_type"),
        (act("head", yaw_rad="0.1", pitch_rad=0.0), "bad_type"),
        (act("walk_to", x_m=None, y_m=0.0), "bad_type"),
        (act("speak", text=42), "bad_type"),
        (act("gesture", name=["wave"]), "bad_type"),
        ({"name": 3, "params": {}}, "bad_type"),
        (act("head", yaw_rad=0.0), "bad_params"),
        (act("head", yaw_rad=0.0, pitch_rad=0.0, speed=1.0), "bad_params"),
        ({"name": "turn", "params": [1.0]}, "bad_params"),
        (["turn", 1.0], "bad_params"),
        (act("dance"), "unknown_action"),
        (act("gesture", name="moonwalk"), "unknown_gesture"),
        (act("posture", name="Handstand"), "unknown_posture"),
        (act("head", yaw_rad=2.5, pitch_rad=0.0), "joint_limit"),
        (act("head", yaw_rad=0.0, pitch_rad=0.0, duration_s=0.01), "bad_value"),
        (act("speak", text="   "), "bad_text"),
        (act("speak", text="x" * 5000), "bad_text"),
        (act("speak", text="hello\x00there"), "bad_text"),
    ],
)
def test_malformed_actions_are_rejected_with_a_reason(
    action: object, reason: str, world: World, limits: Limits, standing: RobotState
) -> None:
    verdict = validate(action, standing, limits, world)  # type: ignore[arg-type]
    assert not verdict.accepted
    assert verdict.reasons == (reason,), verdict.detail
    assert verdict.detail


def test_speech_is_accepted_and_leaves_the_state(world: World, limits: Limits, standing: RobotState) -> None:
    verdict = validate(act("speak", text="Hello, nice to meet you!\nHow are you?"), standing, limits, world)
    assert verdict.accepted
    assert verdict.end_state == standing


def test_errors_name_the_choices(world: World, limits: Limits, standing: RobotState) -> None:
    detail = validate(act("gesture", name="moonwalk"), standing, limits, world).detail
    assert "wave" in detail and "nod" in detail
    assert "walk_to" in validate(act("fly"), standing, limits, world).detail


def test_validate_does_not_change_the_world(world: World, limits: Limits, standing: RobotState) -> None:
    before = dict(world.states())
    validate(act("walk_to", x_m=0.5, y_m=0.0), world.state("nao-a"), limits, world)
    validate(act("gesture", name="wave"), world.state("nao-a"), limits, world)
    assert dict(world.states()) == before


def test_tighter_limits_reject_what_defaults_accept(
    world: World, limits: Limits, standing: RobotState
) -> None:
    slow = dataclasses.replace(limits, velocity_scale=0.2)
    assert validate(act("gesture", name="wave"), standing, limits, world).accepted
    assert "velocity_limit" in validate(act("gesture", name="wave"), standing, slow, world).reasons


def test_other_robot_pose_comes_from_the_world(world: World, limits: Limits, standing: RobotState) -> None:
    assert world.others("nao-a") == {"nao-b": POSE_B}
