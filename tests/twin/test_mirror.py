"""The mirror tracks the robots: after a sequence its state is the sequence's final keyframes and poses."""

from __future__ import annotations

import math

import pytest

from twin.library import Behaviours
from twin.mirror import Mirror, MirrorError
from twin.world import UserSpec, World


@pytest.fixture
def fresh() -> World:
    w = World(
        robots={"nao-a": (0.0, 0.4, 0.0), "nao-b": (0.0, -0.4, 0.0)}, user=UserSpec((1.2, 0.0, math.pi))
    )
    yield w
    w.close()


def test_state_after_a_sequence_equals_the_final_keyframes(fresh: World, lib: Behaviours) -> None:
    mirror = Mirror(fresh)
    b_before = fresh.state("nao-b")
    mirror.apply("nao-a", {"name": "posture", "params": {"name": "Stand"}})
    mirror.apply("nao-a", {"name": "head", "params": {"yaw_rad": 0.4, "pitch_rad": -0.2, "duration_s": 1.0}})
    mirror.apply("nao-a", {"name": "gesture", "params": {"name": "nod"}})  # relative: ends where it began
    mirror.apply("nao-a", {"name": "gesture", "params": {"name": "point_left"}})
    state = fresh.state("nao-a")
    expected = dict(lib.postures["Stand"].joints)
    expected.update({"HeadYaw": 0.4, "HeadPitch": -0.2})
    assert dict(state.joints) == pytest.approx(expected, abs=1e-9)
    assert state.posture == "Stand"
    # the other robot did not move
    assert fresh.state("nao-b") == b_before


def test_a_gesture_that_does_not_rest_ends_at_its_last_keyframe(fresh: World, lib: Behaviours) -> None:
    mirror = Mirror(fresh)
    mirror.apply("nao-a", {"name": "posture", "params": {"name": "Crouch"}})
    mirror.apply("nao-a", {"name": "posture", "params": {"name": "Sit"}})
    assert dict(fresh.state("nao-a").joints) == pytest.approx(dict(lib.postures["Sit"].joints))
    assert fresh.state("nao-a").posture == "Sit"


def test_walking_moves_the_pose_and_a_rejection_changes_nothing(fresh: World) -> None:
    mirror = Mirror(fresh)
    mirror.apply("nao-a", {"name": "turn", "params": {"angle_rad": math.pi / 2}})
    mirror.apply("nao-a", {"name": "walk_to", "params": {"x_m": 0.5, "y_m": 0.0, "theta_rad": 0.0}})
    assert fresh.state("nao-a").pose == pytest.approx((0.0, 0.9, math.pi / 2))
    before = fresh.state("nao-a")
    with pytest.raises(MirrorError) as err:
        # facing +y, robot B is straight behind
        mirror.apply("nao-a", {"name": "walk_to", "params": {"x_m": -1.3, "y_m": 0.0}})
    assert "collision_robot" in err.value.verdict.reasons
    assert fresh.state("nao-a") == before


def test_play_steps_through_the_motion_and_ends_at_the_end_state(fresh: World) -> None:
    mirror = Mirror(fresh)
    start = fresh.state("nao-a").joints["RShoulderPitch"]
    seen = []
    for t in mirror.play("nao-a", {"name": "gesture", "params": {"name": "wave"}}, frame_dt_s=0.4):
        seen.append((t, fresh.state("nao-a").joints["RShoulderPitch"]))
    times = [t for t, _ in seen]
    assert times == sorted(times) and times[-1] == pytest.approx(3.2)
    # the arm went up (ShoulderPitch negative) in the middle and came back down
    assert min(v for _, v in seen) < -0.5
    assert seen[-1][1] == pytest.approx(start)
    walk = list(
        mirror.play("nao-b", {"name": "walk_to", "params": {"x_m": -0.5, "y_m": 0.0}}, frame_dt_s=1.0)
    )
    assert len(walk) == 5
    assert fresh.state("nao-b").pose[0] == pytest.approx(-0.5)


def test_a_closed_world_says_so() -> None:
    w = World(robots={"nao-a": (0.0, 0.0, 0.0)}, user=None)
    w.close()
    w.close()  # closing twice is harmless
    with pytest.raises(RuntimeError, match="closed"):
        Mirror(w).apply("nao-a", {"name": "gesture", "params": {"name": "wave"}})


def test_bad_world_and_state_inputs_fail_clearly(lib: Behaviours) -> None:
    from twin.state import RobotState

    with pytest.raises(KeyError, match="Handstand"):
        World(robots={"nao-a": (0.0, 0.0, 0.0)}, initial_posture="Handstand")
    with pytest.raises(ValueError, match="room_m"):
        World(room_m=(0.0, 3.0))
    with pytest.raises(ValueError, match="finite"):
        RobotState.in_posture("nao-a", lib, "Stand", (float("nan"), 0.0, 0.0))
    with pytest.raises(ValueError, match="missing"):
        RobotState("nao-a", {"HeadYaw": 0.0})
