"""The twin adapter: nao_client drives PyBullet NAO twins instead of real robots (twin-only mode).

All robots served by one process share one :class:`TwinRoom` (one twin World, so each robot's
camera sees the other). An action runs by letting the twin's validator resolve it from the twin
robot's current state and moving the robot to the state it leaves, taking ``time_scale`` times
the action's real duration (0: at once), interruptible by :meth:`TwinAdapter.stop`. The twin's
head camera gives the frames.
"""

from __future__ import annotations

import threading
from collections.abc import Mapping
from typing import Any, ClassVar

from nao_client.adapters.base import AdapterError, Frame, RobotEvent


class TwinRoom:
    """One twin World for every robot of a config, shared by the adapters of one process."""

    _shared: ClassVar[dict[int, TwinRoom]] = {}
    _shared_lock: ClassVar[threading.Lock] = threading.Lock()

    def __init__(self, cfg: Any) -> None:
        from twin.world import world_from_config_values

        poses = {a.robot_id: tuple(a.pose) for a in cfg.agents}
        self.world = world_from_config_values(cfg.twin.room_m, cfg.twin.user_pose, poses)
        self.time_scale = float(cfg.bridge.twin_time_scale)
        self.users = 0

    @classmethod
    def shared(cls, cfg: Any) -> TwinRoom:
        """The room for ``cfg`` (one per config object in a process)."""
        with cls._shared_lock:
            room = cls._shared.get(id(cfg))
            if room is None:
                room = cls._shared[id(cfg)] = TwinRoom(cfg)
            room.users += 1
            return room

    def release(self) -> None:
        with self._shared_lock:
            self.users -= 1
            if self.users <= 0:
                for key, room in list(self._shared.items()):
                    if room is self:
                        del self._shared[key]
                self.world.close()


class TwinAdapter:
    """Drives one robot of a :class:`TwinRoom`."""

    def __init__(self, robot_id: str, room: TwinRoom) -> None:
        if robot_id not in room.world.robot_ids:
            raise AdapterError(f"the twin has no robot {robot_id!r}; it has {', '.join(room.world.robot_ids)}")
        self.robot_id = robot_id
        self.room = room
        self._stop = threading.Event()
        self.stops = 0
        self.performed: list[dict[str, Any]] = []

    def perform(self, action: Mapping[str, Any]) -> str:
        from twin.validator import validate

        self._stop.clear()
        world = self.room.world
        with world.lock:
            verdict = validate(dict(action), world.state(self.robot_id), world.limits, world)
        if not verdict.accepted:
            # the guard accepted it against its own model: the two models disagree
            raise AdapterError(f"the twin cannot do {action['name']}: {verdict.detail}")
        wait_s = verdict.duration_s * self.room.time_scale
        if wait_s > 0 and self._stop.wait(wait_s):
            raise AdapterError(f"{action['name']} stopped")
        if verdict.end_state is not None:
            world.set_state(verdict.end_state)
        self.performed.append(dict(action))
        return f"twin {action['name']} ({verdict.duration_s:.1f} s)"

    def stop(self) -> None:
        self.stops += 1
        self._stop.set()

    def frame(self, camera: str) -> Frame:
        if camera != "top":
            raise AdapterError("the twin renders the top camera only")
        image = self.room.world.head_camera(self.robot_id)
        h, w = int(image.shape[0]), int(image.shape[1])
        return Frame(w, h, image.tobytes())

    def poll_events(self) -> list[RobotEvent]:
        return []

    def close(self) -> None:
        self.room.release()
