"""The twin adapter: nao_client drives PyBullet NAO twins instead of real robots (twin-only mode).

All robots served by one process share one :class:`TwinRoom` (one twin World, so each robot's
camera sees the other). An action runs through the twin's mirror: it is resolved from the twin
robot's current state with the validator's own trajectory code and played, taking ``time_scale``
times its real duration (0: jump to the end at once), interruptible by :meth:`TwinAdapter.stop`.
The twin's head camera gives the frames.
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
        from twin.mirror import Mirror
        from twin.world import world_from_settings

        self.world = world_from_settings(cfg.twin, {a.robot_id: a.pose for a in cfg.agents})
        self.mirror = Mirror(self.world)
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
            raise AdapterError(
                f"the twin has no robot {robot_id!r}; it has {', '.join(room.world.robot_ids)}"
            )
        self.robot_id = robot_id
        self.room = room
        self._stop = threading.Event()
        self.stops = 0
        self.performed: list[dict[str, Any]] = []

    def perform(self, action: Mapping[str, Any]) -> str:
        from twin.mirror import MirrorError

        self._stop.clear()
        scale = self.room.time_scale
        try:
            if scale <= 0:
                verdict = self.room.mirror.apply(self.robot_id, dict(action))
                duration = verdict.duration_s
            else:
                # step through the motion so a stop leaves the twin where the robot would be
                duration = 0.0
                last = 0.0
                for t in self.room.mirror.play(self.robot_id, dict(action), frame_dt_s=0.05):
                    if self._stop.wait((t - last) * scale):
                        raise AdapterError(f"{action['name']} stopped after {t:.2f} s")
                    last = duration = t
        except MirrorError as exc:
            # the guard accepted it against its own model: the two models disagree
            raise AdapterError(f"the twin cannot do it: {exc}") from None
        self.performed.append(dict(action))
        return f"twin {action['name']} ({duration:.1f} s)"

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
