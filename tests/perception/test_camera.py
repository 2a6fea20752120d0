"""Camera cues with OpenCV on a real photo, synthetic clips and the twin's head-camera renders."""

from __future__ import annotations

import math

import numpy as np
import pytest

from m2hri_edge.perception.camera import FrameError, as_frames

pytest.importorskip("cv2", reason="camera cues need opencv-python-headless<5 (the vision extra)")


def _place(photo: np.ndarray, where: str, width: int = 1536) -> np.ndarray:
    """The photo on a wider grey canvas, at its left, centre or right third."""
    h, w, _ = photo.shape
    canvas = np.full((h, width, 3), 90, np.uint8)
    x = {"left": 0, "centre": (width - w) // 2, "right": width - w}[where]
    canvas[:, x : x + w] = photo
    return canvas


def test_astronaut_photo_has_one_frontal_face(cue_extractor, astronaut):
    report = cue_extractor.analyse(astronaut)
    assert len(report.faces) == 1 and report.faces[0].frontal
    x, y, w, h = report.faces[0].box
    # the face of the astronaut photo is around (220, 110) in the 512 x 512 image
    assert abs(x + w / 2 - 225) < 30 and abs(y + h / 2 - 115) < 30
    cues = report.cues
    assert (cues.faces, cues.user_facing, cues.people, cues.user_position) == (1, True, 1, "centre")
    assert "the user is looking at you" in cues.describe()


@pytest.mark.parametrize("where", ["left", "centre", "right"])
def test_position_follows_the_face(cue_extractor, astronaut, where):
    assert cue_extractor.cues(_place(astronaut, where)).user_position == where


@pytest.mark.parametrize("name", ["coffee", "chelsea", "rocket", "grey wall", "noise"])
def test_no_face_where_there_is_none(cue_extractor, name):
    from skimage import data

    if name == "grey wall":
        frame = np.full((240, 320, 3), 128, np.uint8)
    elif name == "noise":
        frame = np.random.default_rng(0).integers(0, 256, (240, 320, 3), dtype=np.uint8)
    else:
        frame = np.ascontiguousarray(getattr(data, name)())
    cues = cue_extractor.cues(frame)
    assert cues.faces == 0 and cues.user_facing is False and cues.user_position is None


def test_mirrored_photo_still_one_face(cue_extractor, astronaut):
    cues = cue_extractor.cues(np.ascontiguousarray(astronaut[:, ::-1]))
    assert cues.faces == 1 and cues.user_facing


def _wave_clip(photo: np.ndarray, frames: int = 6, moving: bool = True) -> np.ndarray:
    clip = []
    for t in range(frames):
        f = photo.copy()
        x = 300 + (30 if (moving and t % 2) else 0)
        f[40:110, x : x + 35] = (120, 70, 50)  # a hand beside the face, swinging left and right
        clip.append(f)
    return np.stack(clip)


def test_a_hand_swinging_beside_the_face_is_waving(cue_extractor, astronaut):
    assert cue_extractor.cues(_wave_clip(astronaut)).gesture == "waving"


def test_still_hand_and_panning_camera_are_not_waving(cue_extractor, astronaut):
    assert cue_extractor.cues(_wave_clip(astronaut, moving=False)).gesture is None
    panning = np.stack([np.roll(astronaut, 15 * t, axis=1) for t in range(6)])
    assert cue_extractor.cues(panning).gesture is None
    # a single frame cannot show a wave
    assert cue_extractor.cues(_wave_clip(astronaut)[-1]).gesture is None


def test_frames_are_validated():
    with pytest.raises(FrameError, match="uint8"):
        as_frames(np.zeros((240, 320, 3), np.float32))
    with pytest.raises(FrameError, match="shape"):
        as_frames(np.zeros((2, 2, 240, 320, 3), np.uint8))
    with pytest.raises(FrameError, match="too small"):
        as_frames(np.zeros((8, 8, 3), np.uint8))
    rgba = np.zeros((240, 320, 4), np.uint8)
    assert as_frames(rgba).shape == (1, 240, 320, 3)
    assert as_frames(np.zeros((240, 320), np.uint8)).shape == (1, 240, 320, 3)


# -- the twin's head cameras ------------------------------------------------------------------

ROBOTS = {"nao_a": (0.0, 0.6, 0.0), "nao_b": (0.0, -0.6, 0.0)}


def _twin_views(user_pose: tuple[float, float, float] | None) -> dict[str, np.ndarray]:
    pytest.importorskip("pybullet", reason="the twin needs pybullet (the twin extra)")
    world_mod = pytest.importorskip("twin.world")
    user = world_mod.UserSpec(user_pose) if user_pose is not None else None
    with world_mod.World(robots=ROBOTS, user=user) as world:
        return {rid: world.head_camera(rid, 320, 240) for rid in ROBOTS}


def test_twin_render_shows_the_users_face_and_the_empty_room_none(cue_extractor):
    views = _twin_views((1.2, 0.6, math.pi))
    cues = cue_extractor.cues(views["nao_a"])
    assert cues.faces == 1 and cues.user_facing and cues.user_position == "centre"
    for frame in _twin_views(None).values():
        assert cue_extractor.cues(frame).faces == 0


@pytest.mark.parametrize("front_of, other", [("nao_a", "nao_b"), ("nao_b", "nao_a")])
def test_facing_cue_picks_the_robot_the_user_stands_in_front_of(cue_extractor, front_of, other):
    x, y, _ = ROBOTS[front_of]
    views = _twin_views((x + 1.2, y, math.pi))  # 1.2 m in front of that robot, looking at it
    assert cue_extractor.cues(views[front_of]).user_facing is True
    assert cue_extractor.cues(views[other]).user_facing is False
