"""Property-based tests (hypothesis) around the limits, on the real validator."""

from __future__ import annotations

import math
from types import MappingProxyType

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from twin.library import Gesture, Keyframe, load_behaviours
from twin.limits import HEAD_COUPLING, default_limits, head_pitch_range
from twin.state import RobotState
from twin.validator import validate, validate_gesture

LIMITS = default_limits()
START = RobotState.in_posture("nao-a", load_behaviours(), "StandInit", (0.0, 0.4, 0.0)).with_joints(
    {"HeadYaw": 0.0, "HeadPitch": 0.0}
)
SETTINGS = settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


def test_the_coupling_table_is_symmetric_and_inside_the_plain_range() -> None:
    for yaw, lo, hi in HEAD_COUPLING:
        assert head_pitch_range(-yaw) == (lo, hi)
        assert -0.6720 - 1e-3 <= lo < hi <= 0.5149 + 1e-3


@SETTINGS
@given(yaw=st.floats(-2.3, 2.3), pitch=st.floats(-0.8, 0.7))
def test_head_moves_are_accepted_exactly_inside_the_coupled_limits(world, yaw: float, pitch: float) -> None:
    verdict = validate(
        {"name": "head", "params": {"yaw_rad": yaw, "pitch_rad": pitch, "duration_s": 3.0}},
        START,
        LIMITS,
        world,
    )
    lo, hi = head_pitch_range(yaw)
    inside_end = abs(yaw) <= 2.0857 and lo <= pitch <= hi
    if verdict.accepted:
        assert inside_end
        assert verdict.end_state.joints["HeadYaw"] == yaw
    elif not inside_end:
        assert set(verdict.reasons) & {"head_coupling", "joint_limit"}
    # a straight path that stays 5 mrad inside the coupled range everywhere must be accepted
    path = [(yaw * u, pitch * u) for u in np.linspace(0.0, 1.0, 200)]
    if abs(yaw) <= 2.08 and all(
        head_pitch_range(y)[0] + 0.005 <= p <= head_pitch_range(y)[1] - 0.005 for y, p in path
    ):
        assert verdict.accepted, verdict.detail


ARM_JOINTS = [
    "LShoulderPitch",
    "LShoulderRoll",
    "LElbowYaw",
    "LElbowRoll",
    "LWristYaw",
    "RElbowRoll",
    "RWristYaw",
]


@SETTINGS
@given(joint=st.sampled_from(ARM_JOINTS), over=st.floats(-0.6, 0.6))
def test_a_keyframe_past_a_joint_limit_is_always_a_joint_limit(world, joint: str, over: float) -> None:
    lo, hi = LIMITS.joint_range[joint]
    value = (hi + over) if over > 0 else (lo + over)
    g = Gesture(
        "probe",
        "",
        (Keyframe(1.5, MappingProxyType({joint: value})), Keyframe(3.0, MappingProxyType({}), rest=True)),
    )
    verdict = validate_gesture(g, START, LIMITS, world)
    if abs(over) > 1e-5:
        assert "joint_limit" in verdict.reasons
        assert joint in verdict.detail


@SETTINGS
@given(x=st.floats(-2.5, 2.5), y=st.floats(-2.5, 2.5), theta=st.floats(-3.0, 3.0))
def test_an_accepted_walk_ends_inside_the_room_and_clear_of_everyone(
    world, x: float, y: float, theta: float
) -> None:
    verdict = validate(
        {"name": "walk_to", "params": {"x_m": x, "y_m": y, "theta_rad": theta}}, START, LIMITS, world
    )
    if not verdict.accepted:
        assert set(verdict.reasons) <= {"walk_limit", "out_of_room", "collision_robot", "collision_user"}
        return
    gx, gy, _ = verdict.end_state.pose
    r = LIMITS.robot_radius_m
    assert math.hypot(x, y) <= LIMITS.max_walk_m + 1e-9
    assert abs(gx) + r <= world.room_m[0] / 2 - LIMITS.wall_margin_m + 1e-6
    assert abs(gy) + r <= world.room_m[1] / 2 - LIMITS.wall_margin_m + 1e-6
    bx, by, _ = world.state("nao-b").pose
    assert math.hypot(gx - bx, gy - by) >= 2 * r + LIMITS.robot_clearance_m - 1e-6
    ux, uy, _ = world.user.pose
    assert math.hypot(gx - ux, gy - uy) >= r + LIMITS.user_radius_m + LIMITS.personal_space_m - 1e-6


anything = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-10, 10),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=5),
    st.lists(st.floats(), max_size=2),
)


@SETTINGS
@given(
    name=st.sampled_from(["head", "walk_to", "turn", "gesture", "posture", "speak", "??"]),
    params=st.dictionaries(
        st.sampled_from(
            ["yaw_rad", "pitch_rad", "duration_s", "x_m", "y_m", "theta_rad", "angle_rad", "name", "text"]
        ),
        anything,
        max_size=4,
    ),
)
def test_garbage_never_raises_and_non_finite_is_never_accepted(world, name: str, params: dict) -> None:
    verdict = validate({"name": name, "params": params}, START, LIMITS, world)
    assert isinstance(verdict.accepted, bool) and verdict.detail
    if any(isinstance(v, float) and not math.isfinite(v) for v in params.values()):
        assert not verdict.accepted
    if any(isinstance(v, bool) for v in params.values()):
        assert not verdict.accepted
