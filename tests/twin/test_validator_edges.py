"""The validator at its edges: numbers no float can hold, a squat that is not a stance, a head move that
cuts a corner of NAOqi's coupled range between two time samples."""

from __future__ import annotations

import re
from types import MappingProxyType

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from twin.library import Behaviours, Gesture, Keyframe, LibraryError, load_behaviours_from
from twin.limits import HEAD_YAW_RANGE, Limits, head_pitch_range
from twin.state import RobotState
from twin.trajectory import Trajectory, head_trajectory, straight_line, to_vector
from twin.validator import head_coupling_breach, validate, validate_gesture
from twin.world import World

POSE_A = (0.0, 0.4, 0.0)  # the conftest world's robot nao-a


def act(action_name: str, **params: object) -> dict:
    return {"name": action_name, "params": params}


# -- D4: integers too large for a float -------------------------------------------------------------


@pytest.mark.parametrize(
    ("action", "reason", "where"),
    [
        (act("head", yaw_rad=0.1, pitch_rad=0.0, duration_s=10**400), "bad_value", "head.duration_s"),
        (act("head", yaw_rad=-(10**400), pitch_rad=0.0), "joint_limit", "head.yaw_rad"),
        (act("walk_to", x_m=10**400, y_m=0.0), "walk_limit", "walk_to.x_m"),
        (act("turn", angle_rad=2**1024), "walk_limit", "turn.angle_rad"),
        # past Python's int -> str digit limit: the message must not try to print it
        (act("walk_to", x_m=0.1, y_m=0.0, theta_rad=10**5000), "walk_limit", "walk_to.theta_rad"),
    ],
)
def test_an_integer_too_large_for_a_float_is_rejected_cleanly(
    action: dict, reason: str, where: str, world: World, limits: Limits, standing: RobotState
) -> None:
    verdict = validate(action, standing, limits, world)
    assert not verdict.accepted and verdict.reasons == (reason,)
    assert where in verdict.detail and "too large" in verdict.detail and len(verdict.detail) < 200


def test_a_huge_integer_as_a_parameter_name_is_named_briefly(
    world: World, limits: Limits, standing: RobotState
) -> None:
    verdict = validate({"name": "turn", "params": {10**5000: 1}}, standing, limits, world)
    assert verdict.reasons == ("bad_params",) and "an integer of" in verdict.detail


# -- D5: a squat is not a stance ----------------------------------------------------------------------


@pytest.mark.parametrize(
    "action",
    [act("walk_to", x_m=0.3, y_m=0.0), act("turn", angle_rad=0.5), act("gesture", name="wave"),
     act("gesture", name="celebrate")],
)
def test_nothing_that_needs_standing_is_approved_from_a_squat(
    action: dict, world: World, limits: Limits, lib: Behaviours
) -> None:
    crouch = RobotState.in_posture("nao-a", lib, "Crouch", POSE_A)
    verdict = validate(action, crouch, limits, world)
    assert verdict.reasons == ("wrong_posture",), verdict.detail
    assert "Crouch" in verdict.detail and "send posture StandInit first" in verdict.detail


def test_from_a_squat_the_planner_stands_up_first_then_walks(
    world: World, limits: Limits, lib: Behaviours
) -> None:
    crouch = RobotState.in_posture("nao-a", lib, "Crouch", POSE_A)
    assert validate(act("gesture", name="nod"), crouch, limits, world).accepted  # head only: any posture
    up = validate(act("posture", name="StandInit"), crouch, limits, world)
    assert up.accepted and up.end_state is not None
    assert validate(act("walk_to", x_m=0.3, y_m=0.0), up.end_state, limits, world).accepted


def test_only_the_upright_postures_are_standing(lib: Behaviours) -> None:
    assert {n for n, p in lib.postures.items() if p.standing} == {"StandInit", "Stand", "StandZero"}
    assert lib.postures["Crouch"].support == "feet"  # balance is still checked over both feet


@pytest.mark.parametrize(
    ("extra", "message"),
    [('standing = "yes"', "expected true or false"), ("standing = true", "cannot be standing")],
)
def test_a_posture_file_cannot_mark_a_seated_posture_standing(
    tmp_path, extra: str, message: str, lib: Behaviours
) -> None:
    joints = "\n".join(f"{j} = {v}" for j, v in lib.postures["Sit"].joints.items())
    postures = tmp_path / "postures.toml"
    postures.write_text(
        f'[postures.Sit]\nsupport = "seated"\n{extra}\n[postures.Sit.joints]\n{joints}\n', encoding="utf-8"
    )
    gestures = tmp_path / "gestures.toml"
    gestures.write_text("", encoding="utf-8")
    with pytest.raises(LibraryError, match=f"postures.Sit.standing: .*{message}"):
        load_behaviours_from(gestures, postures)


# -- D6: the coupled head range, checked along each segment ------------------------------------------


def _sampled_inside(traj: Trajectory, limits: Limits) -> bool:
    """The former check: coupled range at time samples at most ``sample_dt_s`` apart."""
    _, qs, _ = traj.samples(limits.sample_dt_s)
    return all(head_pitch_range(q[0])[0] <= q[1] <= head_pitch_range(q[0])[1] for q in qs)


def _dense_excess(y0: float, p0: float, y1: float, p1: float, n: int = 4001) -> float:
    worst = -1.0
    for f in np.linspace(0.0, 1.0, n):
        yaw, pitch = y0 + f * (y1 - y0), p0 + f * (p1 - p0)
        lo, hi = head_pitch_range(yaw)
        worst = max(worst, lo - pitch, pitch - hi)
    return worst


# (start yaw, start pitch, goal yaw, goal pitch, duration): fast moves across a corner of the table
CORNER_CUTS = [
    (-1.727, 0.24, -0.727, 0.29, 0.25),  # over the dip of the upper limit at yaw -1.527
    (1.727, 0.24, 0.727, 0.29, 0.25),  # its mirror image
    (-1.82, -0.38, -0.65, -0.39, 0.25),  # under the bump of the lower limit at yaw -1.527
]


@pytest.mark.parametrize(("y0", "p0", "y1", "p1", "duration"), CORNER_CUTS)
def test_a_fast_head_move_that_cuts_a_corner_is_rejected(
    y0: float, p0: float, y1: float, p1: float, duration: float, world: World, limits: Limits,
    standing: RobotState,
) -> None:
    start = standing.with_joints({"HeadYaw": y0, "HeadPitch": p0})
    traj = head_trajectory(to_vector(start.joints), y1, p1, duration)
    # the move is a real corner cut: both ends inside, every time sample inside, the path itself outside
    assert _sampled_inside(traj, limits)
    assert _dense_excess(y0, p0, y1, p1) > 0.02
    verdict = validate(act("head", yaw_rad=y1, pitch_rad=p1, duration_s=duration), start, limits, world)
    assert "head_coupling" in verdict.reasons, verdict.detail
    assert "HeadPitch" in verdict.detail


def test_a_gesture_whose_keyframes_cut_a_corner_is_rejected(
    world: World, limits: Limits, standing: RobotState
) -> None:
    y0, p0, y1, p1, _ = CORNER_CUTS[0]
    g = Gesture("corner", "", (
        Keyframe(1.0, MappingProxyType({"HeadYaw": y0, "HeadPitch": 0.0})),
        Keyframe(1.5, MappingProxyType({"HeadPitch": p0})),
        Keyframe(1.75, MappingProxyType({"HeadYaw": y1, "HeadPitch": p1})),
        Keyframe(3.0, MappingProxyType({}), rest=True),
    ), requires="any")
    verdict = validate_gesture(g, standing, limits, world)
    assert "head_coupling" in verdict.reasons and "t=1.5" in verdict.detail, verdict.detail


head_point = st.tuples(st.floats(*HEAD_YAW_RANGE), st.floats(-0.68, 0.52))


@settings(max_examples=300, deadline=None)
@given(a=head_point, b=head_point)
def test_the_segment_check_agrees_with_a_dense_walk_along_the_segment(
    a: tuple[float, float], b: tuple[float, float], limits: Limits
) -> None:
    q0, q1 = np.zeros(26), np.zeros(26)
    q0[:2], q1[:2] = a, b
    breach = head_coupling_breach(straight_line(q0, q1, 0.3), limits, ("HeadYaw", "HeadPitch", *("j",) * 24))
    excess = _dense_excess(a[0], a[1], b[0], b[1], n=801)
    if excess > 1e-4:
        assert breach, f"{a} -> {b} leaves the range by {excess:.4f} rad"
    if breach:
        # exact, not cautious: a breach it reports is there on the dense walk too
        amount = float(re.search(r"by ([0-9.]+) rad", breach).group(1))  # type: ignore[union-attr]
        assert excess > amount - 2e-3
