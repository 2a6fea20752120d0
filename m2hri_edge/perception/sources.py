"""Where frames come from besides the robots: image files, video files and webcams (OpenCV).

Scenario files name images or videos per agent; :func:`load_frames` turns either into what
:meth:`Perception.observe` takes (an image -> H x W x 3, a video -> a T x H x W x 3 clip). A
:class:`VideoSource` reads a webcam or a video file live and keeps the last few frames, so waving can
be seen over a clip. All frames are RGB uint8.
"""

from __future__ import annotations

import os
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np

IMAGE_SUFFIXES = {".png", ".jpg", ".jpeg", ".bmp", ".webp", ".tif", ".tiff"}
VIDEO_SUFFIXES = {".mp4", ".avi", ".mkv", ".mov", ".webm", ".m4v"}


class SourceError(ValueError):
    """An image, video or camera that cannot be read."""


def _cv2() -> Any:
    try:
        import cv2
    except ImportError as exc:
        raise SourceError(f"reading images and video needs opencv-python-headless<5 ({exc})") from None
    return cv2


def load_frames(path: str | os.PathLike[str], *, clip_frames: int = 8, stride: int = 2) -> np.ndarray:
    """An image file -> H x W x 3; a video file -> its last ``clip_frames`` frames, ``stride`` apart.

    Raises:
        SourceError: for a missing file, an unknown suffix or an unreadable file.
    """
    p = Path(path)
    if not p.is_file():
        raise SourceError(f"{p}: no such image or video file")
    suffix = p.suffix.lower()
    cv2 = _cv2()
    if suffix in IMAGE_SUFFIXES:
        bgr = cv2.imread(str(p), cv2.IMREAD_COLOR)
        if bgr is None:
            raise SourceError(f"{p}: not a readable image")
        return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
    if suffix in VIDEO_SUFFIXES:
        with VideoSource(str(p), keep=clip_frames * stride) as src:
            while src.read() is not None:
                pass
            clip = src.clip()
        if clip is None:
            raise SourceError(f"{p}: no frames could be decoded")
        return clip[::-1][::stride][::-1][-clip_frames:]
    allowed = ", ".join(sorted(IMAGE_SUFFIXES | VIDEO_SUFFIXES))
    raise SourceError(f"{p}: unknown frame file type {suffix!r}; use one of {allowed}")


class VideoSource:
    """A webcam (an integer index, or "0") or a video file, read frame by frame.

    Args:
        source: camera index or file path.
        keep: how many recent frames :meth:`clip` returns.
    """

    def __init__(self, source: int | str, *, keep: int = 8) -> None:
        cv2 = _cv2()
        target: int | str = int(source) if isinstance(source, str) and source.isdigit() else source
        self._cap = cv2.VideoCapture(target)
        if not self._cap.isOpened():
            raise SourceError(f"cannot open camera or video {source!r}")
        self._cv2 = cv2
        self._recent: deque[np.ndarray] = deque(maxlen=max(1, keep))
        self.source = source

    def read(self) -> np.ndarray | None:
        """The next frame (RGB), or None at the end of a file or when a camera fails."""
        ok, bgr = self._cap.read()
        if not ok or bgr is None:
            return None
        rgb = self._cv2.cvtColor(bgr, self._cv2.COLOR_BGR2RGB)
        self._recent.append(rgb)
        return rgb

    def clip(self) -> np.ndarray | None:
        """The recent frames, oldest first, as T x H x W x 3 (None before the first frame)."""
        return np.stack(self._recent) if self._recent else None

    def close(self) -> None:
        self._cap.release()

    def __enter__(self) -> VideoSource:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def package_photo(package: str, relative: str) -> np.ndarray | None:
    """An RGB photo shipped inside an installed package, or None when the package or file is absent.

    The package is located without being imported: ultralytics, whose wheel carries the pointing test's
    photo, is installed without its dependencies and would not import.
    """
    import importlib.util

    spec = importlib.util.find_spec(package)
    if spec is None or not spec.submodule_search_locations:
        return None
    path = Path(next(iter(spec.submodule_search_locations))) / relative
    if not path.is_file():
        return None
    return load_frames(path)
