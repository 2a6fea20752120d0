"""The visible scene's fixed bodies, built on a World's first render: the room, the user with a face
photo, each robot's trim colour."""

from __future__ import annotations

import math
from typing import Any

from twin.library import DATA_DIR

FACE_TEXTURE = DATA_DIR / "user_face.png"


def build_room(pb: Any, c: int, room_m: tuple[float, float]) -> None:
    """The floor and four walls of a room of ``room_m`` (x by y, centred on the origin) in client ``c``."""
    w, d = room_m
    floor = pb.createVisualShape(
        pb.GEOM_BOX, halfExtents=[w / 2, d / 2, 0.005], rgbaColor=[0.62, 0.56, 0.48, 1], physicsClientId=c
    )
    pb.createMultiBody(0, -1, floor, basePosition=[0, 0, -0.005], physicsClientId=c)
    wall_h = 2.4
    for (cx, cy, hx, hy), rgba in (
        ((w / 2, 0, 0.02, d / 2), [0.80, 0.82, 0.85, 1]),
        ((-w / 2, 0, 0.02, d / 2), [0.80, 0.82, 0.85, 1]),
        ((0, d / 2, w / 2, 0.02), [0.74, 0.78, 0.82, 1]),
        ((0, -d / 2, w / 2, 0.02), [0.74, 0.78, 0.82, 1]),
    ):
        shape = pb.createVisualShape(
            pb.GEOM_BOX, halfExtents=[hx, hy, wall_h / 2], rgbaColor=rgba, physicsClientId=c
        )
        pb.createMultiBody(0, -1, shape, basePosition=[cx, cy, wall_h / 2], physicsClientId=c)


def build_user(pb: Any, c: int, pose: tuple[float, float, float], face_height_m: float,
               look_down_rad: float) -> dict[str, int]:
    """A seated-height person at ``pose`` (x_m, y_m, theta_rad): body, head, and a face photo on the front of
    the head, the face plane tilted down by ``look_down_rad``; returns the bodies by scene name.

    The face is a textured quad (not a textured sphere) so it shows only on the side the user faces:
    a robot behind the user must not see a face.
    """
    bodies: dict[str, int] = {}
    x, y, th = pose
    h = face_height_m
    orn = pb.getQuaternionFromEuler([0, 0, th])
    body_h = max(h - 0.22, 0.3)
    torso = pb.createVisualShape(
        pb.GEOM_CYLINDER, radius=0.16, length=body_h, rgbaColor=[0.2, 0.32, 0.55, 1], physicsClientId=c
    )
    bodies["user_body"] = pb.createMultiBody(
        0, -1, torso, basePosition=[x, y, body_h / 2], baseOrientation=orn, physicsClientId=c
    )
    # a narrow neck: the shoulders stay low enough not to hide the chin from a 58 cm robot's camera
    neck = pb.createVisualShape(
        pb.GEOM_CYLINDER, radius=0.05, length=0.16, rgbaColor=[0.45, 0.33, 0.22, 1], physicsClientId=c
    )
    back_x, back_y = x - 0.05 * math.cos(th), y - 0.05 * math.sin(th)
    bodies["user_neck"] = pb.createMultiBody(
        0, -1, neck, basePosition=[back_x, back_y, body_h + 0.06], physicsClientId=c
    )
    # the back of the head sits behind the face plane, so it never covers the photo
    back = 0.04
    head = pb.createVisualShape(
        pb.GEOM_SPHERE, radius=0.1, rgbaColor=[0.45, 0.33, 0.22, 1], physicsClientId=c
    )
    hx, hy = x - back * math.cos(th), y - back * math.sin(th)
    bodies["user_head"] = pb.createMultiBody(
        0, -1, head, basePosition=[hx, hy, h], physicsClientId=c
    )
    half = 0.14
    # a quad in the x=0 plane, wound to face +x of its body frame (the way the user looks); seen from
    # there +y is the viewer's right, so u grows with y
    verts = [[0, half, -half], [0, -half, -half], [0, -half, half], [0, half, half]]
    uvs = [[1, 0], [0, 0], [0, 1], [1, 1]]
    face = pb.createVisualShape(
        pb.GEOM_MESH,
        vertices=verts,
        indices=[0, 2, 1, 0, 3, 2],
        uvs=uvs,
        normals=[[1, 0, 0]] * 4,
        meshScale=[1, 1, 1],
        physicsClientId=c,
    )
    fx, fy = x + 0.07 * math.cos(th), y + 0.07 * math.sin(th)
    face_orn = pb.getQuaternionFromEuler([0, look_down_rad, th])
    body = pb.createMultiBody(
        0, -1, face, basePosition=[fx, fy, h], baseOrientation=face_orn, physicsClientId=c
    )
    tex = pb.loadTexture(str(FACE_TEXTURE), physicsClientId=c)
    pb.changeVisualShape(body, -1, textureUniqueId=tex, rgbaColor=[1, 1, 1, 1], physicsClientId=c)
    bodies["user_face"] = body
    return bodies


def trim_rgba(i: int) -> list[float]:
    """The trim colour (RGBA) of the ``i``-th robot in the scene."""
    # NAO V6 ships with orange or blue trim; a third robot gets grey
    return [[0.95, 0.45, 0.08, 1], [0.18, 0.45, 0.90, 1], [0.5, 0.5, 0.5, 1]][min(i, 2)]
