"""Joint, head-coupling, balance and locomotion limits of a NAO V6, and the planner's static bounds.

:data:`ACTION_BOUNDS` is static (no model file needed) so the planner can build its JSON schema from it.
:func:`default_limits` reads joint ranges and velocities from the NAO model (qibullet's URDF) and adds NAOqi's
coupled head limits: the allowed HeadPitch range depends on HeadYaw, so the head does not hit the shoulders.
"""

from __future__ import annotations

import bisect
import functools
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

# Plain head ranges from Aldebaran's NAO V6 joint documentation (radians).
HEAD_YAW_RANGE = (-2.0857, 2.0857)
HEAD_PITCH_RANGE = (-0.6720, 0.5149)

# NAOqi's head anti-collision table (HeadYaw, HeadPitch min, HeadPitch max), negative yaw half; the positive
# half is its mirror image. Values between points are interpolated linearly, as NAOqi does.
_HEAD_COUPLING_NEG = (
    (-2.086017, -0.449073, 0.330041),
    (-1.526988, -0.330041, 0.200015),
    (-1.089958, -0.430049, 0.300022),
    (-0.903033, -0.479965, 0.330041),
    (-0.756077, -0.548033, 0.370010),
    (-0.486074, -0.671951, 0.422021),
    (0.0, -0.671951, 0.515047),
)
HEAD_COUPLING: tuple[tuple[float, float, float], ...] = _HEAD_COUPLING_NEG + tuple(
    (-y, lo, hi) for y, lo, hi in reversed(_HEAD_COUPLING_NEG[:-1])
)

# NAO's fastest documented walk (ALMotion moveTo defaults): forward 0.1 m/s, turning about 0.5 rad/s.
WALK_SPEED_MPS = 0.1
TURN_SPEED_RAD_S = 0.5
MAX_WALK_M = 2.0

# Static parameter bounds of the planner's numeric action parameters: (low, high), inclusive.
ACTION_BOUNDS: dict[str, dict[str, tuple[float, float]]] = {
    "head": {
        "yaw_rad": HEAD_YAW_RANGE,
        "pitch_rad": HEAD_PITCH_RANGE,
        "duration_s": (0.2, 10.0),
    },
    "walk_to": {
        "x_m": (-MAX_WALK_M, MAX_WALK_M),
        "y_m": (-MAX_WALK_M, MAX_WALK_M),
        "theta_rad": (-math.pi, math.pi),
    },
    "turn": {"angle_rad": (-math.pi, math.pi)},
}


def head_pitch_range(
    yaw_rad: float, table: tuple[tuple[float, float, float], ...] = HEAD_COUPLING
) -> tuple[float, float]:
    """The (min, max) HeadPitch allowed at ``yaw_rad``, interpolated from NAOqi's table.

    Example:
        >>> head_pitch_range(0.0)
        (-0.671951, 0.515047)
    """
    yaws = [row[0] for row in table]
    if yaw_rad <= yaws[0]:
        return table[0][1], table[0][2]
    if yaw_rad >= yaws[-1]:
        return table[-1][1], table[-1][2]
    i = bisect.bisect_right(yaws, yaw_rad)
    (y0, lo0, hi0), (y1, lo1, hi1) = table[i - 1], table[i]
    w = (yaw_rad - y0) / (y1 - y0)
    return lo0 + w * (lo1 - lo0), hi0 + w * (hi1 - hi0)


@dataclass(frozen=True)
class Limits:
    """Everything the validator checks against; immutable, built once.

    Attributes:
        joint_range: joint name -> (lower, upper) in radians (LHand/RHand: 0 closed .. 1 open).
        joint_velocity: joint name -> maximum speed in rad/s.
        velocity_scale: fraction of the maximum speed a trajectory may use (keeps a margin for tracking).
        head_coupling: NAOqi's (yaw, pitch min, pitch max) table.
        self_collision_margin_m: closest distance allowed between non-adjacent links.
        balance_margin_m: how far inside the support polygon the centre of mass must stay.
        walk_balance_margin_m: the stricter margin required before walking (the walk shifts the weight).
        max_walk_m: longest walk_to per command; walk_speed_mps and turn_speed_rad_s give its duration.
        robot_radius_m: radius of the circle that covers a NAO's footprint, arms at its sides.
        user_radius_m: radius of the user's footprint; personal_space_m is kept free around it.
        robot_clearance_m: gap kept between two robots.
        wall_margin_m: gap kept to the room's walls.
        sample_dt_s: the longest time step between checked samples of a trajectory.
        max_speech_chars: longest speak text.
    """

    joint_range: Mapping[str, tuple[float, float]]
    joint_velocity: Mapping[str, float]
    velocity_scale: float = 0.9
    head_coupling: tuple[tuple[float, float, float], ...] = HEAD_COUPLING
    self_collision_margin_m: float = 0.002
    balance_margin_m: float = 0.005
    walk_balance_margin_m: float = 0.02
    max_walk_m: float = MAX_WALK_M
    walk_speed_mps: float = WALK_SPEED_MPS
    turn_speed_rad_s: float = TURN_SPEED_RAD_S
    robot_radius_m: float = 0.17
    user_radius_m: float = 0.25
    personal_space_m: float = 0.35
    robot_clearance_m: float = 0.10
    wall_margin_m: float = 0.10
    sample_dt_s: float = 0.15
    max_speech_chars: int = 2000
    # flat arrays in the model's joint order, for the validator's vector checks
    joint_names: tuple[str, ...] = field(default=())

    def head_pitch_range(self, yaw_rad: float) -> tuple[float, float]:
        """The HeadPitch range allowed at ``yaw_rad`` (coupled limits)."""
        return head_pitch_range(yaw_rad, self.head_coupling)


@functools.lru_cache(maxsize=1)
def default_limits() -> Limits:
    """The NAO V6 limits: joint ranges and velocities from the model, NAOqi's head coupling, defaults."""
    from twin.model import load_description

    desc = load_description()
    ranges = {j.name: (j.lower_rad, j.upper_rad) for j in desc.joints}
    return Limits(
        joint_range=MappingProxyType(ranges),
        joint_velocity=MappingProxyType({j.name: j.velocity_rad_s for j in desc.joints}),
        joint_names=desc.joint_names,
    )
