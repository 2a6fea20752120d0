"""The robot adapter contract: how nao_client drives one robot (real NAO, twin, or a fake).

The server calls :meth:`RobotAdapter.perform` from that robot's worker thread and
:meth:`RobotAdapter.stop` from any thread, possibly while ``perform`` runs: ``stop`` must halt
motion promptly and make the running ``perform`` return or raise :class:`AdapterError`.
Actions arrive as library mappings ``{"name": ..., "params": {...}}`` already approved by the twin
and re-validated by the guard; NAOqi's (or the twin's) own names stay inside each adapter.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

ACTION_NAMES = ("speak", "gesture", "posture", "head", "walk_to", "turn")


class AdapterError(RuntimeError):
    """The robot could not do what was asked (or was stopped while doing it)."""


@dataclass(frozen=True)
class Frame:
    """One camera image: ``height`` x ``width`` RGB pixels, row-major, 3 bytes each."""

    width: int
    height: int
    rgb: bytes

    def __post_init__(self) -> None:
        if len(self.rgb) != self.width * self.height * 3:
            raise ValueError(
                f"frame of {self.width}x{self.height} needs {self.width * self.height * 3} bytes, "
                f"got {len(self.rgb)}"
            )


@dataclass(frozen=True)
class RobotEvent:
    """Something the robot reports on its own: "fall", "battery", "touch" or "emergency_stop"."""

    kind: str
    data: Mapping[str, Any] = field(default_factory=dict)


@runtime_checkable
class RobotAdapter(Protocol):
    """Drives one robot.

    Example:
        >>> adapter.perform({"name": "head", "params": {"yaw_rad": 0.3, "pitch_rad": 0.0, "duration_s": 1.0}})
        'head moved'
    """

    robot_id: str

    def perform(self, action: Mapping[str, Any]) -> str:
        """Runs one action to completion; returns a short detail; raises AdapterError on failure."""
        ...

    def stop(self) -> None:
        """Halts all motion and speech now; safe to call from any thread, at any time."""
        ...

    def frame(self, camera: str) -> Frame:
        """The latest image from the "top" or "bottom" camera."""
        ...

    def poll_events(self) -> list[RobotEvent]:
        """Events since the last call (never blocks for long)."""
        ...

    def close(self) -> None:
        """Releases the connection; the adapter is unusable afterwards."""
        ...
