"""Offscreen frames (TinyRenderer): the scene shows both robots, a head camera sees the user's face."""

from __future__ import annotations

import math

import numpy as np
import pytest

from twin.world import UserSpec, World

ROBOTS = {"nao-a": (0.0, 0.4, 0.0), "nao-b": (0.0, -0.4, 0.0)}


def _accent_pixels(img: np.ndarray) -> tuple[int, int]:
    r, g, b = (img[:, :, i].astype(int) for i in range(3))
    orange = (r > 180) & (g > 60) & (g < 160) & (b < 80)
    blue = (b > 190) & (r < 90) & (g > 70) & (g < 150)
    return int(orange.sum()), int(blue.sum())


@pytest.fixture(scope="module")
def scene() -> World:
    w = World(robots=ROBOTS, user=UserSpec((1.2, 0.0, math.pi)))
    yield w
    w.close()


def test_a_scene_frame_shows_both_robots(scene: World) -> None:
    with World(robots={}, user=None) as empty:
        room = empty.scene_image(320, 240, "side")
    frame = scene.scene_image(320, 240, "side")
    assert frame.shape == (240, 320, 3) and frame.dtype == np.uint8
    assert frame.std() > 10  # not a blank image
    changed = np.any(np.abs(frame.astype(int) - room.astype(int)) > 30, axis=2)
    assert changed.mean() > 0.03
    orange, blue = _accent_pixels(frame)
    # robot A wears orange trim, robot B blue; the empty room has neither
    assert orange > 30 and blue > 30, (orange, blue)
    assert _accent_pixels(room) == (0, 0)


def test_a_single_robot_scene_lacks_the_other_colour() -> None:
    with World(robots={"nao-a": ROBOTS["nao-a"]}, user=None) as one:
        orange, blue = _accent_pixels(one.scene_image(320, 240, "side"))
    assert orange > 30 and blue == 0


def test_the_scene_follows_the_mirror(scene: World) -> None:
    before = scene.scene_image(320, 240, "side")
    state = scene.state("nao-b")
    scene.set_state(state.with_joints({"RShoulderPitch": -1.2, "LShoulderPitch": -1.2}))
    try:
        after = scene.scene_image(320, 240, "side")
    finally:
        scene.set_state(state)
    assert np.abs(after.astype(int) - before.astype(int)).sum() > 0


def test_head_camera_frame_shape(scene: World) -> None:
    frame = scene.head_camera("nao-a", width=320, height=240)
    assert frame.shape == (240, 320, 3) and frame.dtype == np.uint8
    assert frame.std() > 5
    with pytest.raises(KeyError):
        scene.head_camera("nao-z")


def _faces(img: np.ndarray) -> int:
    cv2 = pytest.importorskip("cv2", reason="face detection needs OpenCV: pip install 'm2hri-edge[vision]'")
    cascade = cv2.CascadeClassifier(cv2.data.haarcascades + "haarcascade_frontalface_default.xml")
    return len(cascade.detectMultiScale(cv2.cvtColor(img, cv2.COLOR_RGB2GRAY), 1.1, 4))


@pytest.mark.parametrize("robot", ["nao-a", "nao-b"])
def test_a_robot_the_user_faces_sees_a_face(robot: str) -> None:
    x, y, _ = ROBOTS[robot]
    facing = math.atan2(y - 0.0, x - 1.2)
    with World(robots=ROBOTS, user=UserSpec((1.2, 0.0, facing))) as w:
        assert _faces(w.head_camera(robot)) >= 1


def test_a_user_standing_in_front_of_a_robot_is_seen() -> None:
    with World(robots=ROBOTS, user=UserSpec((1.2, 0.4, math.pi))) as w:
        assert _faces(w.head_camera("nao-a")) >= 1


def test_no_face_in_an_empty_room_or_behind_the_user() -> None:
    with World(robots=ROBOTS, user=None) as empty:
        assert _faces(empty.head_camera("nao-a")) == 0
        assert _faces(empty.head_camera("nao-b")) == 0
    with World(robots=ROBOTS, user=UserSpec((1.2, 0.0, 0.0))) as away:
        assert _faces(away.head_camera("nao-a")) == 0
        assert _faces(away.head_camera("nao-b")) == 0
