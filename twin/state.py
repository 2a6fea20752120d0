"""The state of one robot as the twin tracks it: joint angles, posture and pose in the room."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, replace
from types import MappingProxyType
from typing import Any

from twin.library import NAO_JOINTS, Behaviours

# "keep the current posture name" (None is a meaningful value: the posture is unknown)
KEEP: Any = type("Keep", (), {"__repr__": lambda self: "KEEP"})()


@dataclass(frozen=True)
class RobotState:
    """Immutable snapshot of one robot.

    Attributes:
        robot_id: which robot.
        joints: every NAO body joint -> angle (radians; hands 0..1).
        posture: the last posture reached (None once a move left the posture's legs).
        pose: (x_m, y_m, theta_rad) of the robot on the floor, in room coordinates.
    """

    robot_id: str
    joints: Mapping[str, float]
    posture: str | None = "StandInit"
    pose: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        missing = [j for j in NAO_JOINTS if j not in self.joints]
        if missing:
            raise ValueError(f"RobotState {self.robot_id!r}: joints missing {', '.join(missing)}")
        joints = {j: float(self.joints[j]) for j in NAO_JOINTS}
        x, y, th = (float(v) for v in self.pose)
        if not all(math.isfinite(v) for v in (*joints.values(), x, y, th)):
            raise ValueError(f"RobotState {self.robot_id!r}: joint angles and pose must be finite")
        object.__setattr__(self, "joints", MappingProxyType(joints))
        object.__setattr__(self, "pose", (x, y, math.atan2(math.sin(th), math.cos(th))))

    @classmethod
    def in_posture(
        cls,
        robot_id: str,
        behaviours: Behaviours,
        posture: str = "StandInit",
        pose: tuple[float, float, float] = (0.0, 0.0, 0.0),
    ) -> RobotState:
        """A robot resting in a library posture at ``pose``."""
        if posture not in behaviours.postures:
            raise KeyError(
                f"unknown posture {posture!r}; postures are {', '.join(sorted(behaviours.postures))}"
            )
        return cls(robot_id, dict(behaviours.postures[posture].joints), posture, pose)

    def with_joints(self, joints: Mapping[str, float], posture: str | None = KEEP) -> RobotState:
        """A copy with ``joints`` updated and the posture name kept (or replaced by ``posture``)."""
        merged = dict(self.joints)
        merged.update(joints)
        return replace(self, joints=merged, posture=self.posture if posture is KEEP else posture)

    def with_pose(self, pose: tuple[float, float, float]) -> RobotState:
        return replace(self, pose=pose)

    def to_dict(self) -> dict[str, Any]:
        return {
            "robot_id": self.robot_id,
            "joints": dict(self.joints),
            "posture": self.posture,
            "pose": list(self.pose),
        }
