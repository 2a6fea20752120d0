"""Offscreen rendering with PyBullet's TinyRenderer (CPU, no display): scene stills and head cameras.

Transcript videos (``m2hri twin render``) are in :mod:`twin.replay`.
"""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from twin.world import World


def render_view(
    world: World,
    eye: np.ndarray,
    target: np.ndarray,
    up: np.ndarray,
    width: int,
    height: int,
    fov_deg: float = 50.0,
    near: float = 0.05,
    far: float = 20.0,
) -> np.ndarray:
    """One RGB frame (height, width, 3) uint8 from ``eye`` looking at ``target``."""
    if not (8 <= width <= 4096 and 8 <= height <= 4096):
        raise ValueError(f"image size must be within 8..4096 pixels, got {width}x{height}")
    pb = world._pb
    c = world.client_id
    view = pb.computeViewMatrix(
        [float(v) for v in eye], [float(v) for v in target], [float(v) for v in up], physicsClientId=c
    )
    proj = pb.computeProjectionMatrixFOV(fov_deg, width / height, near, far, physicsClientId=c)
    _, _, rgba, _, _ = pb.getCameraImage(
        width,
        height,
        view,
        proj,
        renderer=pb.ER_TINY_RENDERER,
        lightDirection=[0.4, -0.6, 1.0],
        shadow=0,
        flags=pb.ER_NO_SEGMENTATION_MASK,
        physicsClientId=c,
    )
    img = np.asarray(rgba, dtype=np.uint8).reshape(height, width, 4)
    return np.ascontiguousarray(img[:, :, :3])


def scene_camera(world: World, view: str = "overview") -> tuple[np.ndarray, np.ndarray]:
    """Eye and target of a named scene camera: "overview" (behind and above the user) or "side"."""
    xs = [s.pose[0] for s in world.states().values()]
    ys = [s.pose[1] for s in world.states().values()]
    if world.user is not None:
        xs.append(world.user.pose[0])
        ys.append(world.user.pose[1])
    cx = float(np.mean(xs)) if xs else 0.0
    cy = float(np.mean(ys)) if ys else 0.0
    target = np.array([cx - 0.15, cy, 0.4])
    if view == "side":
        eye = np.array([cx, cy - 2.2, 1.2])
    elif view == "overview":
        # from the user's side of the room, so the robots face the viewer
        ux = world.user.pose[0] if world.user is not None else cx + 1.0
        direction = 1.0 if ux >= cx else -1.0
        eye = np.array([cx + direction * 1.9, cy - 1.3, 1.6])
    else:
        raise ValueError(f"unknown view {view!r}; use 'overview' or 'side'")
    w, d = world.room_m
    # stay inside the walls so the camera does not look at the back of a wall
    eye[0] = float(np.clip(eye[0], -w / 2 + 0.1, w / 2 - 0.1))
    eye[1] = float(np.clip(eye[1], -d / 2 + 0.1, d / 2 - 0.1))
    return eye, target


def render_scene(world: World, width: int = 640, height: int = 480, view: str = "overview") -> np.ndarray:
    """A still of the scene from a named camera."""
    eye, target = scene_camera(world, view)
    return render_view(world, eye, target, np.array([0.0, 0.0, 1.0]), width, height, fov_deg=55.0)


def save_png(path: str | Path, image: np.ndarray) -> None:
    """Writes an RGB uint8 image as PNG (OpenCV if present, else Pillow)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    try:
        import cv2

        if not cv2.imwrite(str(path), image[:, :, ::-1]):
            raise OSError(f"OpenCV could not write {path}")
    except ImportError:
        from PIL import Image

        Image.fromarray(image).save(path)
