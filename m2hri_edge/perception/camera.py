"""Camera cues from one robot's frames: faces, where the user is, facing, people, waving, pointing.

Each robot sees the room through its own camera, so each gets its own cues. A *frontal* face in a
robot's camera means the user is looking at that robot, which the coordinator reads as evidence of
whom the user addresses. Detection uses the Haar cascades that ``opencv-python-headless<5`` ships
(frontal and profile faces); people are counted by their faces, frontal or profile. OpenCV's HOG
person detector was tried and left out: it needs whole standing bodies, which a robot 58 cm tall
rarely sees, and it reported a phantom person in the test photo. Waving is read from motion beside
the face over a short clip of frames. Pointing comes from MediaPipe's pose landmarks
(:mod:`m2hri_edge.perception.pose`), when mediapipe is installed.

Frames are ``uint8`` arrays, H x W x 3 RGB (or RGBA, or H x W grey); a clip is T x H x W x 3, oldest
first, and its last frame is the one analysed for faces. OpenCV is imported on first use.
"""

from __future__ import annotations

import logging
import threading
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from m2hri_edge.perception.pose import Pointing, make_estimator
from m2hri_edge.types import Record, VisualCues

log = logging.getLogger(__name__)

Box = tuple[int, int, int, int]  # x, y, w, h in pixels of the analysed frame


class FrameError(ValueError):
    """A frame of the wrong shape or dtype."""


@dataclass(frozen=True)
class Face(Record):
    """One detected face; ``frontal`` is False for a profile (a head turned away)."""

    box: Box
    frontal: bool


@dataclass(frozen=True)
class CueReport(Record):
    """Everything the extractor found in one frame or clip, with its cost."""

    cues: VisualCues
    faces: tuple[Face, ...]
    size: tuple[int, int]
    elapsed_s: float
    hand_motion: float = 0.0
    pointing: Pointing | None = None


def as_frames(frames: Any) -> np.ndarray:
    """Validates a frame or clip and returns it as T x H x W x 3 uint8 RGB.

    Raises:
        FrameError: for another dtype or shape, naming what was received.
    """
    a = np.asarray(frames)
    if a.dtype != np.uint8:
        raise FrameError(f"frames must be uint8 images, got dtype {a.dtype}")
    if a.ndim == 2:
        a = np.repeat(a[None, :, :, None], 3, axis=3)
    elif a.ndim == 3 and a.shape[2] in (3, 4):
        a = a[None]
    elif a.ndim == 3:
        # a clip of grey frames (T x H x W)
        a = np.repeat(a[..., None], 3, axis=3)
    elif a.ndim != 4 or a.shape[3] not in (3, 4):
        raise FrameError(f"expected H x W x 3, H x W or T x H x W x 3 frames, got shape {a.shape}")
    a = a[..., :3]
    if a.shape[1] < 16 or a.shape[2] < 16:
        raise FrameError(f"frames are too small to analyse: {a.shape[2]} x {a.shape[1]} pixels")
    return a


def _overlap(a: Box, b: Box) -> float:
    """Intersection over the smaller box's area."""
    x0, y0 = max(a[0], b[0]), max(a[1], b[1])
    x1, y1 = min(a[0] + a[2], b[0] + b[2]), min(a[1] + a[3], b[1] + b[3])
    inter = max(0, x1 - x0) * max(0, y1 - y0)
    return inter / max(1, min(a[2] * a[3], b[2] * b[3]))


def _position(cx: float, width: int) -> str:
    third = width / 3
    return "left" if cx < third else ("right" if cx > 2 * third else "centre")


class CueExtractor:
    """Turns one robot's frames into :class:`~m2hri_edge.types.VisualCues`.

    Args:
        min_face_px: smallest face side searched (pixels of the analysed frame).
        max_side_px: larger frames are downscaled to this before detection, for speed.
        face_min_weight: face detections below this cascade score are ignored.
        scale_step: ratio between the cascade's search scales; 1.2 found the same faces as 1.1 on the
            test photos and twin renders in a third of the time.
        pointing: look for a pointing arm with MediaPipe's pose model (left out, with a warning, when
            mediapipe is not installed).

    Example:
        >>> CueExtractor().cues(frame)
        VisualCues(faces=1, user_facing=True, user_position='centre', people=1, ...)
    """

    def __init__(
        self,
        *,
        min_face_px: int = 20,
        max_side_px: int = 640,
        face_min_weight: float = 2.5,
        scale_step: float = 1.2,
        pointing: bool = True,
    ) -> None:
        try:
            import cv2
        except ImportError as exc:
            raise ImportError(f"camera cues need OpenCV: pip install 'm2hri-edge[vision]' ({exc})") from None
        self._cv2 = cv2
        root = cv2.data.haarcascades  # type: ignore[attr-defined]  # cv2.data is missing from its stubs
        self._frontal = cv2.CascadeClassifier(root + "haarcascade_frontalface_default.xml")
        self._profile = cv2.CascadeClassifier(root + "haarcascade_profileface.xml")
        if self._frontal.empty() or self._profile.empty():
            raise RuntimeError(
                f"OpenCV's Haar cascades are missing from {root}; use opencv-python-headless<5"
            )
        self.min_face_px = min_face_px
        self.max_side_px = max_side_px
        self.face_min_weight = face_min_weight
        self.scale_step = scale_step
        self.pointing = pointing
        self._pose: Any = None  # built on first use: loading the pose graph takes about 0.5 s
        # cascade objects are not documented as thread-safe
        self._lock = threading.Lock()

    def _pointing(self, rgb: np.ndarray) -> Pointing | None:
        if not self.pointing:
            return None
        if self._pose is None:
            self._pose = make_estimator()
            if self._pose is None:
                log.warning("mediapipe is not installed: camera cues leave out pointing")
                self.pointing = False
                return None
        return self._pose.pointing(rgb)

    def _grey(self, rgb: np.ndarray) -> np.ndarray:
        cv2 = self._cv2
        grey = cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY)
        scale = self.max_side_px / max(grey.shape)
        if scale < 1.0:
            grey = cv2.resize(grey, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
        return grey

    def _detect(self, cascade: Any, grey: np.ndarray) -> list[Box]:
        size = (self.min_face_px, self.min_face_px)
        found = cascade.detectMultiScale3(grey, self.scale_step, 5, minSize=size, outputRejectLevels=True)
        boxes, _, weights = found
        # the cascade's final-stage score separates faces (4-8 on photos and twin renders) from the
        # clutter that merely survives grouping (about 1)
        return [
            (int(b[0]), int(b[1]), int(b[2]), int(b[3]))
            for b, w in zip(boxes, np.ravel(weights), strict=True)
            if w >= self.face_min_weight
        ]

    def _faces(self, grey: np.ndarray) -> list[Face]:
        # no histogram equalisation: on renders and plain rooms (large flat walls) it flattens the face
        # itself and the cascade misses it
        faces = [Face(b, True) for b in self._detect(self._frontal, grey)]
        if faces:
            # profiles cost twice a frontal pass; they only matter when nobody looks at this robot
            return faces
        # the profile cascade knows one side only; the mirrored image finds the other
        w = grey.shape[1]
        profiles = self._detect(self._profile, grey)
        for x, y, bw, bh in self._detect(self._profile, self._cv2.flip(grey, 1)):
            profiles.append((w - x - bw, y, bw, bh))
        for p in profiles:
            if all(_overlap(p, f.box) < 0.3 for f in faces):
                faces.append(Face(p, False))
        return faces

    def _hand_motion(self, greys: list[np.ndarray], face: Box) -> tuple[float, float]:
        """Motion beside the face (hand zones) and on the face itself, as moving-pixel fractions."""
        cv2 = self._cv2
        x, y, w, h = face
        H, W = greys[-1].shape
        zones = [
            (max(0, x - 3 * w), max(0, y - 2 * h), max(0, x - w // 4), min(H, y + 2 * h)),
            (min(W, x + w + w // 4), max(0, y - 2 * h), min(W, x + 4 * w), min(H, y + 2 * h)),
        ]
        blurred = [cv2.GaussianBlur(g, (5, 5), 0) for g in greys]
        best = 0.0
        diffs = [cv2.absdiff(a, b) > 25 for a, b in zip(blurred[:-1], blurred[1:], strict=True)]
        for x0, y0, x1, y1 in zones:
            if x1 - x0 < 4 or y1 - y0 < 4:
                continue
            # a waving hand moves in most consecutive pairs, not just once
            per_pair = [float(d[y0:y1, x0:x1].mean()) for d in diffs]
            best = max(best, float(np.median(per_pair)))
        face_motion = float(np.median([float(d[y : y + h, x : x + w].mean()) for d in diffs]))
        return best, face_motion

    def analyse(self, frames: Any) -> CueReport:
        """Detects faces and waving in a frame or clip; see the module docstring for shapes."""
        t0 = time.perf_counter()
        clip = as_frames(frames)
        with self._lock:
            greys = [self._grey(f) for f in clip[-8:]]
            grey = greys[-1]
            faces = self._faces(grey)
            main = max(faces, key=lambda f: (f.frontal, f.box[2] * f.box[3]), default=None)
            gesture = None
            hand = 0.0
            pointing = None
            if main is not None and len(greys) >= 3:
                hand, face_motion = self._hand_motion(greys, main.box)
                # the whole picture moving (the robot turning its head) is not a wave
                if hand > 0.04 and face_motion < 0.5 * hand:
                    gesture = "waving"
            if gesture is None:
                # not only where a face was found: a user pointing away often shows no face the
                # cascades know (a profile, a shout), and the pose model has its own person detector
                pointing = self._pointing(clip[-1])
                gesture = pointing.describe() if pointing is not None else None
        position = _position(main.box[0] + main.box[2] / 2, grey.shape[1]) if main is not None else None
        cues = VisualCues(
            faces=len(faces),
            user_facing=any(f.frontal for f in faces),
            user_position=position,
            people=len(faces),
            gesture=gesture,
        )
        size = (int(grey.shape[1]), int(grey.shape[0]))
        return CueReport(cues, tuple(faces), size, time.perf_counter() - t0, round(hand, 4), pointing)

    def cues(self, frames: Any) -> VisualCues:
        """Just the cues of :meth:`analyse`."""
        return self.analyse(frames).cues
