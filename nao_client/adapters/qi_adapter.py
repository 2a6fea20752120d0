"""The real NAO adapter, over NAOqi's ``qi`` messaging library (``pip install qi==3.1.5``).

Mapping of the action library onto NAOqi (the only module that knows NAOqi's names):

* ``speak(text)`` -> ``ALTextToSpeech.say`` (or ``ALAnimatedSpeech.say`` with ``animated_speech``);
* ``gesture(name)`` -> ``ALMotion.angleInterpolation`` over the keyframes the twin resolved and
  checked (:func:`twin.trajectory.gesture_trajectory`), so the robot plays what was validated;
* ``posture(name)`` -> ``ALRobotPosture.goToPosture`` (the library uses NAOqi's posture names);
* ``head(yaw, pitch, duration)`` -> ``ALMotion.angleInterpolation`` on HeadYaw/HeadPitch;
* ``walk_to(x, y, theta)`` / ``turn(angle)`` -> ``ALMotion.moveTo`` (relative, like the library);
* stop -> ``ALMotion.stopMove`` + ``ALMotion.killAll`` + ``ALTextToSpeech.stopAll``;
* camera -> ``ALVideoDevice.subscribeCamera`` / ``getImageRemote`` (RGB, 320x240);
* events -> ``ALMemory.getData`` polled on a background thread (fall, battery, touch, chest button).
"""

from __future__ import annotations

import collections
import logging
import threading
import time
from collections.abc import Callable, Mapping
from typing import Any

from nao_client.adapters.base import AdapterError, Frame, RobotEvent

log = logging.getLogger(__name__)

_CAMERA_INDEX = {"top": 0, "bottom": 1}
_RESOLUTION_QVGA = 1  # 320x240
_COLORSPACE_RGB = 11
_POSTURE_SPEED = 0.6
# ALMemory keys -> event kind; touches and the chest button report 1.0 while pressed
_TOUCH_KEYS = ("FrontTactilTouched", "MiddleTactilTouched", "RearTactilTouched")
_FALL_KEY = "robotHasFallen"
_CHEST_KEY = "ChestButtonPressed"
_BATTERY_KEY = "Device/SubDeviceList/Battery/Charge/Sensor/Value"
_BATTERY_STEP = 0.05


class QiAdapter:
    """Drives one NAO through a ``qi.Session``.

    Args:
        robot_id: the robot's id in the config.
        url: NAOqi's address, e.g. ``tcp://192.168.1.11:9559``.
        animated_speech: speak with ALAnimatedSpeech instead of ALTextToSpeech.
        timeout_s: bound on connecting and on each stop/camera call.
        joint_state: returns the robot's current joint angles by name (the guard's model), used to
            resolve relative gestures; when None they are read from ``ALMotion.getAngles``.
        event_period_s: how often ALMemory is polled for events.
    """

    def __init__(
        self,
        robot_id: str,
        url: str,
        *,
        animated_speech: bool = False,
        timeout_s: float = 10.0,
        joint_state: Callable[[], Mapping[str, float]] | None = None,
        event_period_s: float = 0.2,
    ) -> None:
        import qi

        self.robot_id = robot_id
        self.url = url
        self.timeout_s = timeout_s
        self._joint_state = joint_state
        self._session = qi.Session()
        future = self._session.connect(url, _async=True)
        # wait() returns the state (Running on timeout), and hasError() blocks until the end
        future.wait(int(timeout_s * 1000))
        if not future.isFinished() or future.hasError():
            detail = future.error() if future.isFinished() else f"no answer in {timeout_s} s"
            self._session.close()
            raise AdapterError(f"cannot reach NAOqi of {robot_id} at {url}: {detail}")
        try:
            self._motion = self._session.service("ALMotion")
            self._posture = self._session.service("ALRobotPosture")
            self._tts = self._session.service("ALTextToSpeech")
            self._speech = self._session.service("ALAnimatedSpeech") if animated_speech else self._tts
            self._video = self._session.service("ALVideoDevice")
        except RuntimeError as exc:
            self._session.close()
            raise AdapterError(f"NAOqi of {robot_id} at {url} lacks a service: {exc}") from None
        try:
            self._memory: Any = self._session.service("ALMemory")
        except RuntimeError:
            self._memory = None
            log.warning("%s: no ALMemory service; robot events are not reported", robot_id)
        self._camera_handles: dict[str, str] = {}
        self._events: collections.deque[RobotEvent] = collections.deque(maxlen=64)
        self._closed = threading.Event()
        self._event_period_s = event_period_s
        self._events_thread = threading.Thread(
            target=self._watch_events, name=f"qi-events-{robot_id}", daemon=True
        )
        if self._memory is not None:
            self._events_thread.start()

    # -- actions ---------------------------------------------------------------------------

    def perform(self, action: Mapping[str, Any]) -> str:
        name, params = action["name"], action["params"]
        try:
            if name == "speak":
                self._speech.say(str(params["text"]))
                return "spoke"
            if name == "gesture":
                names, angles, times = self._gesture_keyframes(str(params["name"]))
                self._motion.angleInterpolation(names, angles, times, True)
                return f"played {params['name']}"
            if name == "posture":
                if not self._posture.goToPosture(str(params["name"]), _POSTURE_SPEED):
                    raise AdapterError(f"goToPosture({params['name']!r}) did not reach the posture")
                return f"in {params['name']}"
            if name == "head":
                d = float(params.get("duration_s", 1.0))
                self._motion.angleInterpolation(
                    ["HeadYaw", "HeadPitch"],
                    [float(params["yaw_rad"]), float(params["pitch_rad"])],
                    [d, d],
                    True,
                )
                return "head moved"
            if name == "walk_to":
                x, y, th = float(params["x_m"]), float(params["y_m"]), float(params.get("theta_rad", 0.0))
                if not self._motion.moveTo(x, y, th):
                    raise AdapterError("moveTo was interrupted or failed")
                return "walked"
            if name == "turn":
                if not self._motion.moveTo(0.0, 0.0, float(params["angle_rad"])):
                    raise AdapterError("moveTo was interrupted or failed")
                return "turned"
        except AdapterError:
            raise
        except RuntimeError as exc:  # qi raises RuntimeError for remote errors and lost connections
            raise AdapterError(f"NAOqi error on {self.robot_id}: {exc}") from None
        raise AdapterError(f"unknown action {name!r}")

    def _gesture_keyframes(self, gesture_name: str) -> tuple[list[str], list[list[float]], list[list[float]]]:
        # the same resolution the twin validated: relative joints, rests and slowed approach included
        import numpy as np

        from twin.library import NAO_JOINTS, load_behaviours
        from twin.limits import default_limits
        from twin.trajectory import gesture_trajectory, to_vector

        gesture = load_behaviours().gestures.get(gesture_name)
        if gesture is None:
            raise AdapterError(f"unknown gesture {gesture_name!r}")
        if self._joint_state is not None:
            start = to_vector(self._joint_state())
        else:
            start = np.array(self._motion.getAngles(list(NAO_JOINTS), True), dtype=float)
        limits = default_limits()
        speed = np.array([limits.joint_velocity[j] * limits.velocity_scale for j in NAO_JOINTS])
        traj = gesture_trajectory(gesture, start, approach_speed=speed)
        moved = sorted(gesture.joints)
        index = {j: i for i, j in enumerate(NAO_JOINTS)}
        times = [float(t) for t in traj.times[1:]]
        angles = [[float(q[index[j]]) for q in traj.q[1:]] for j in moved]
        return moved, angles, [times] * len(moved)

    def stop(self) -> None:
        # fire all three at once and wait briefly: a dead link must not hold up the watchdog
        futures = []
        for service, method in (
            (self._motion, "stopMove"),
            (self._motion, "killAll"),
            (self._tts, "stopAll"),
        ):
            try:
                futures.append(getattr(service, method)(_async=True))
            except RuntimeError as exc:
                log.error("%s: %s failed: %s", self.robot_id, method, exc)
        deadline = time.monotonic() + min(0.5, self.timeout_s)
        for f in futures:
            f.wait(max(1, int((deadline - time.monotonic()) * 1000)))

    # -- sensors ---------------------------------------------------------------------------

    def frame(self, camera: str) -> Frame:
        if camera not in _CAMERA_INDEX:
            raise AdapterError(f"unknown camera {camera!r}; use top or bottom")
        try:
            handle = self._camera_handles.get(camera)
            if handle is None:
                handle = self._video.subscribeCamera(
                    f"m2hri_{self.robot_id}_{camera}",
                    _CAMERA_INDEX[camera],
                    _RESOLUTION_QVGA,
                    _COLORSPACE_RGB,
                    5,
                )
                self._camera_handles[camera] = handle
            image = self._video.getImageRemote(handle)
        except RuntimeError as exc:
            raise AdapterError(f"camera of {self.robot_id}: {exc}") from None
        if not image or len(image) < 7:
            raise AdapterError(f"camera of {self.robot_id} returned no image")
        width, height, data = int(image[0]), int(image[1]), image[6]
        if not isinstance(data, (bytes, bytearray, memoryview)):
            raise AdapterError(f"camera of {self.robot_id} returned {type(data).__name__}, not image bytes")
        return Frame(width, height, bytes(data))

    def _watch_events(self) -> None:
        last: dict[str, float] = {}
        while not self._closed.wait(self._event_period_s):
            for key in (_FALL_KEY, _CHEST_KEY, _BATTERY_KEY, *_TOUCH_KEYS):
                try:
                    value = float(self._memory.getData(key) or 0.0)
                except (RuntimeError, TypeError, ValueError):
                    continue
                before = last.get(key)
                last[key] = value
                if key == _BATTERY_KEY:
                    if before is None or abs(value - before) >= _BATTERY_STEP:
                        self._events.append(RobotEvent("battery", {"charge": value}))
                    else:
                        last[key] = before  # report steps, not jitter
                elif value > 0.5 and (before is None or before <= 0.5):
                    if key == _FALL_KEY:
                        self._events.append(RobotEvent("fall", {}))
                    elif key == _CHEST_KEY:
                        self._events.append(RobotEvent("emergency_stop", {"source": "chest_button"}))
                    else:
                        self._events.append(RobotEvent("touch", {"sensor": key.removesuffix("Touched")}))

    def poll_events(self) -> list[RobotEvent]:
        out = []
        while self._events:
            out.append(self._events.popleft())
        return out

    def close(self) -> None:
        self._closed.set()
        for handle in self._camera_handles.values():
            try:
                self._video.unsubscribe(handle)
            except RuntimeError:
                pass
        self._session.close()
