"""The pointing cue: body landmarks from MediaPipe's pose model, read as "pointing to your left/right/at you".

Why MediaPipe 0.10.21: it is the last release whose wheel still carries the legacy ``mediapipe.solutions``
models inside it (``pose_detection.tflite`` and ``pose_landmark_full.tflite``, 9 MB together), so it runs
with no network; the 1.x wheels ship no models and the Tasks API downloads ``.task`` bundles. It is
installed with ``--no-deps`` (scripts/setup.sh): its declared ``numpy<2`` and ``opencv-contrib-python``
would replace the project's numpy and OpenCV, and it runs with numpy 2 and the headless OpenCV; it
needs protobuf below 7 (protobuf 7 removed ``FieldDescriptor.label``, which its graph setup reads).

The reading of the landmarks is plain geometry, in :func:`pointing_from_landmarks`: an arm points when
it is straight (elbow bent by less than ``max_bend_deg``), reaches out at least ``min_reach`` shoulder
widths, is raised well away from hanging down and is aimed sideways (an arm straight up is not
pointing anywhere in particular). Its side is the side of the image the hand is on,
which is the robot's own left or right (the camera looks where the robot looks). An arm aimed at the
camera is foreshortened instead: the hand stays near the shoulder in the image, at shoulder height,
but is much closer to the camera than the shoulder (MediaPipe's relative depth ``z``). That second
rule rests on ``z``, which is noisy (relaxed arms in the test photos read 1.3-2.9 shoulder widths
nearer than their shoulders), and no real photo of someone pointing at the camera was available to
test it; :meth:`Perception.pointed_at` gets "pointed at this robot" more reliably from the other
robot's camera, which sees the arm from the side.

Example::

    estimator = PoseEstimator()
    pointing = estimator.pointing(frame)   # Pointing(arm='left', direction='right', ...) or None
"""

from __future__ import annotations

import math
import os
import threading
from dataclasses import dataclass
from typing import Any

import numpy as np

from m2hri_edge.types import Record

# MediaPipe pose landmark indices: (shoulder, elbow, wrist) of the person's own left and right arm
ARMS = {"left": (11, 13, 15), "right": (12, 14, 16)}


class PoseUnavailable(ImportError):
    """MediaPipe (with its bundled pose model) is not installed."""


@dataclass(frozen=True)
class Pointing(Record):
    """One arm pointing.

    Attributes:
        arm: the person's own arm, "left" or "right".
        direction: "left" or "right" in this robot's view (its own left or right), or "at you".
        bend_deg: how far the elbow is from straight.
        reach: wrist-to-shoulder distance in the image, in shoulder widths.
    """

    arm: str
    direction: str
    bend_deg: float
    reach: float

    def describe(self) -> str:
        """The gesture as VisualCues shows it: "pointing at you", "pointing to your left"."""
        return "pointing at you" if self.direction == "at you" else f"{SIDEWAYS}{self.direction}"


SIDEWAYS = "pointing to your "


def pointed_side(gesture: str | None) -> str | None:
    """"left" or "right" for a ``VisualCues.gesture`` written by :meth:`Pointing.describe`, else None."""
    if gesture and gesture.startswith(SIDEWAYS):
        side = gesture[len(SIDEWAYS) :]
        return side if side in ("left", "right") else None
    return None


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    cos = float(np.dot(a, b) / max(1e-9, float(np.linalg.norm(a) * np.linalg.norm(b))))
    return math.degrees(math.acos(max(-1.0, min(1.0, cos))))


def pointing_from_landmarks(
    landmarks: np.ndarray,
    aspect: float,
    *,
    min_visibility: float = 0.5,
    max_bend_deg: float = 35.0,
    min_reach: float = 0.9,
    min_raise_deg: float = 50.0,
    toward_camera_depth: float = 0.6,
) -> Pointing | None:
    """Which arm points, and where, from 33 MediaPipe landmarks; None when no arm points.

    Args:
        landmarks: (33, 4) array of x, y (fractions of the image width and height), z (depth relative
            to the hips, in units of the image width; negative is nearer the camera) and visibility.
        aspect: image width over height, so distances are measured in one unit on both axes.
        min_visibility: shoulder, elbow and wrist must all be at least this visible.
        max_bend_deg: the most the elbow may be bent for a pointing arm.
        min_reach: the least wrist-to-shoulder distance, in shoulder widths, for pointing sideways.
        min_raise_deg: the least angle between the arm and straight down (a hanging arm is not pointing).
        toward_camera_depth: for pointing at the camera, how much nearer than the shoulder the wrist
            must be, in shoulder widths.

    Raises:
        ValueError: ``landmarks`` is not a (33, 4) array.
    """
    lm = np.asarray(landmarks, dtype=np.float64)
    if lm.shape != (33, 4):
        raise ValueError(f"expected (33, 4) pose landmarks (x, y, z, visibility), got shape {lm.shape}")
    xy = lm[:, :2] * np.array([aspect, 1.0])  # both axes in units of the image height
    z = lm[:, 2] * aspect
    shoulder_width = float(np.linalg.norm(xy[11] - xy[12]))
    if shoulder_width < 1e-3:
        return None
    found: list[Pointing] = []
    for arm, (s, e, w) in ARMS.items():
        if min(lm[s, 3], lm[e, 3], lm[w, 3]) < min_visibility:
            continue
        upper, fore, whole = xy[e] - xy[s], xy[w] - xy[e], xy[w] - xy[s]
        reach = float(np.linalg.norm(whole)) / shoulder_width
        nearer = (z[s] - z[w]) / shoulder_width
        level = abs(xy[w, 1] - xy[s, 1]) / shoulder_width  # a hand on the chest is well below the shoulder
        if reach < 0.6 and level < 0.5 and nearer >= toward_camera_depth:
            found.append(Pointing(arm, "at you", 0.0, round(reach, 2)))
            continue
        bend = _angle_deg(upper, fore)
        raised = _angle_deg(whole, np.array([0.0, 1.0]))  # image y grows downwards
        sideways = abs(whole[0]) >= 0.5 * float(np.linalg.norm(whole))  # within 60 degrees of level
        if bend <= max_bend_deg and reach >= min_reach and raised >= min_raise_deg and sideways:
            direction = "right" if whole[0] > 0 else "left"
            found.append(Pointing(arm, direction, round(bend, 1), round(reach, 2)))
    # both arms out (a stretch, a shrug) is not pointing at one place
    return found[0] if len(found) == 1 else None


class PoseEstimator:
    """MediaPipe Pose on single frames (the model bundled in the wheel; no network).

    Not thread-safe on its own: :class:`~m2hri_edge.perception.camera.CueExtractor` calls it under its lock.

    Args:
        model_complexity: 1 is ``pose_landmark_full.tflite``, the largest model the wheel ships (0 and 2
            are downloaded on first use, which fails offline).
        min_detection_confidence: the person detector's threshold.

    Raises:
        PoseUnavailable: mediapipe is not installed; the message says how to install it.
    """

    def __init__(self, model_complexity: int = 1, min_detection_confidence: float = 0.5) -> None:
        if model_complexity != 1:
            raise ValueError(
                "only model_complexity=1 is bundled in the mediapipe wheel (0 and 2 are downloaded)"
            )
        os.environ.setdefault("GLOG_minloglevel", "2")  # MediaPipe's C++ logging on stderr
        try:
            from mediapipe.python.solutions import pose
        except ImportError as exc:
            raise PoseUnavailable(
                f"the pointing cue needs mediapipe 0.10.21: pip install --no-deps mediapipe==0.10.21 "
                f"and pip install 'm2hri-edge[pose]' ({exc})"
            ) from None
        self._pose = pose.Pose(
            static_image_mode=True,
            model_complexity=model_complexity,
            min_detection_confidence=min_detection_confidence,
        )
        self._lock = threading.Lock()

    def landmarks(self, rgb: np.ndarray) -> np.ndarray | None:
        """(33, 4) landmarks of the most prominent person in an H x W x 3 uint8 RGB frame, or None."""
        with self._lock:
            result = self._pose.process(np.ascontiguousarray(rgb))
        if result.pose_landmarks is None:
            return None
        return np.array([(p.x, p.y, p.z, p.visibility) for p in result.pose_landmarks.landmark])

    def pointing(self, rgb: np.ndarray) -> Pointing | None:
        """The pointing cue of one frame (see :func:`pointing_from_landmarks`)."""
        lm = self.landmarks(rgb)
        return None if lm is None else pointing_from_landmarks(lm, rgb.shape[1] / rgb.shape[0])

    def close(self) -> None:
        self._pose.close()


def make_estimator() -> Any:
    """A :class:`PoseEstimator`, or None when mediapipe is missing (the cue is then left out)."""
    try:
        return PoseEstimator()
    except PoseUnavailable:
        return None
