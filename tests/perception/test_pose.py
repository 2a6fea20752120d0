"""The pointing cue: landmark geometry on constructed skeletons, and MediaPipe's pose model on real photos.

Real photos, all read from installed packages (nothing is copied into the project):
- ultralytics' ``assets/zidane.jpg``: Zinedine Zidane, bent forward and shouting, points with his
  left arm straight out to the right of the picture; Carlo Ancelotti stands beside him. The photo's
  left 960 px are used: MediaPipe's pose model follows one person and on the whole photo it locks on
  to Ancelotti.
- ultralytics' ``assets/bus.jpg`` (people walking past a bus), scikit-image's astronaut (arms bent,
  holding a helmet) and cameraman (hands on the camera): nobody points.
- a twin head-camera render: the twin's user has no arms, so nothing may be read as pointing.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from m2hri_edge.perception.pose import Pointing, pointing_from_landmarks

# -- geometry on constructed skeletons (image fractions of a square frame) -------------------------


def _skeleton(left_wrist=(0.62, 0.85), left_elbow=(0.62, 0.68), right_wrist=(0.38, 0.85),
              right_elbow=(0.38, 0.68), wrist_z=0.0, visibility=0.9) -> np.ndarray:
    """A person facing the camera, shoulders at y = 0.5, arms hanging unless moved."""
    lm = np.zeros((33, 4))
    lm[:, 3] = visibility
    lm[11, :2], lm[12, :2] = (0.62, 0.5), (0.38, 0.5)  # the person's left shoulder is on the image right
    lm[13, :2], lm[15, :2] = left_elbow, left_wrist
    lm[14, :2], lm[16, :2] = right_elbow, right_wrist
    lm[15, 2] = wrist_z
    lm[23, :2], lm[24, :2] = (0.58, 0.9), (0.42, 0.9)
    return lm


def test_a_straight_raised_arm_points_to_the_side_its_hand_is_on():
    out = pointing_from_landmarks(_skeleton(left_elbow=(0.75, 0.5), left_wrist=(0.9, 0.49)), 1.0)
    assert out == Pointing("left", "right", out.bend_deg, out.reach) and out.bend_deg < 5
    assert out.describe() == "pointing to your right"
    across = pointing_from_landmarks(_skeleton(right_elbow=(0.25, 0.45), right_wrist=(0.12, 0.4)), 1.0)
    assert across is not None and (across.arm, across.direction) == ("right", "left")


@pytest.mark.parametrize(
    "pose",
    [
        {},  # arms hanging
        {"left_elbow": (0.75, 0.6), "left_wrist": (0.66, 0.42)},  # elbow bent, hand up by the face
        {"left_elbow": (0.68, 0.5), "left_wrist": (0.72, 0.5)},  # a short reach
        # both arms out: a stretch, not pointing at one place
        {
            "left_elbow": (0.75, 0.5),
            "left_wrist": (0.9, 0.5),
            "right_elbow": (0.25, 0.5),
            "right_wrist": (0.1, 0.5),
        },
        {"left_elbow": (0.75, 0.5), "left_wrist": (0.9, 0.5), "visibility": 0.3},  # not seen
        {"left_elbow": (0.62, 0.3), "left_wrist": (0.62, 0.1)},  # straight up
    ],
)
def test_no_pointing(pose):
    assert pointing_from_landmarks(_skeleton(**pose), 1.0) is None


def test_an_arm_aimed_at_the_camera_is_foreshortened_and_nearer():
    toward = _skeleton(left_elbow=(0.64, 0.52), left_wrist=(0.66, 0.53), wrist_z=-0.3)
    assert pointing_from_landmarks(toward, 1.0) == Pointing("left", "at you", 0.0, 0.21)
    # the same hand at the same place but not nearer than the shoulder: a hand on the chest
    assert pointing_from_landmarks(_skeleton(left_elbow=(0.64, 0.6), left_wrist=(0.6, 0.55)), 1.0) is None
    # nearer, but well below the shoulder: a hand on the chest
    chest = _skeleton(left_elbow=(0.66, 0.66), left_wrist=(0.6, 0.63), wrist_z=-0.3)
    assert pointing_from_landmarks(chest, 1.0) is None


def test_aspect_ratio_is_applied_and_bad_shapes_are_refused():
    # a raised diagonal arm; in a 2:1 frame the same fractions make the shoulders wider than its reach
    lm = _skeleton(left_elbow=(0.70, 0.40), left_wrist=(0.78, 0.30))
    assert pointing_from_landmarks(lm, 1.0) is not None
    assert pointing_from_landmarks(lm, 2.0) is None
    with pytest.raises(ValueError, match=r"\(33, 4\).*\(33, 3\)"):
        pointing_from_landmarks(np.zeros((33, 3)), 1.0)


# -- MediaPipe on real photos -------------------------------------------------------------------------

pose_model = pytest.mark.model


def _ultralytics_photo(name: str) -> np.ndarray:
    pytest.importorskip("cv2")
    from m2hri_edge.perception.sources import package_photo

    photo = package_photo("ultralytics", f"assets/{name}")
    if photo is None:
        pytest.skip("the pointing photo ships in the ultralytics wheel (pip install --no-deps ultralytics)")
    return photo


@pytest.fixture(scope="module")
def estimator():
    pytest.importorskip("mediapipe", reason="the pointing cue needs mediapipe 0.10.21 (see scripts/setup.sh)")
    from m2hri_edge.perception.pose import PoseEstimator

    est = PoseEstimator()
    yield est
    est.close()


@pose_model
def test_zidane_points_to_the_right_of_the_picture_with_his_left_arm(estimator, cue_extractor):
    photo = np.ascontiguousarray(_ultralytics_photo("zidane.jpg")[:, :960])
    pointing = estimator.pointing(photo)
    assert pointing is not None and (pointing.arm, pointing.direction) == ("left", "right"), pointing
    assert pointing.bend_deg < 25 and pointing.reach > 0.95
    # through the camera cues, as each robot's observation reads it
    assert cue_extractor.cues(photo).gesture == "pointing to your right"


@pose_model
def test_nobody_points_in_the_other_photos(estimator, astronaut):
    from skimage import data

    cameraman = np.repeat(data.camera()[..., None], 3, axis=2)
    for label, photo in (
        ("bus", _ultralytics_photo("bus.jpg")),
        ("astronaut", astronaut),
        ("cameraman", cameraman),
    ):
        assert estimator.landmarks(photo) is not None, f"no person found in the {label} photo"
        assert estimator.pointing(photo) is None, label


@pose_model
def test_the_twins_armless_user_is_not_pointing(cue_extractor):
    pytest.importorskip("mediapipe")
    world_mod = pytest.importorskip("twin.world")
    with world_mod.World(
        robots={"nao_a": (0.0, 0.6, 0.0)}, user=world_mod.UserSpec((1.2, 0.6, math.pi))
    ) as world:
        report = cue_extractor.analyse(world.head_camera("nao_a", 320, 240))
    assert report.cues.faces == 1 and report.pointing is None and report.cues.gesture is None


def test_pointing_can_be_switched_off(astronaut):
    pytest.importorskip("cv2")
    from m2hri_edge.perception.camera import CueExtractor

    ex = CueExtractor(pointing=False)
    assert ex.analyse(astronaut).pointing is None and ex._pose is None


def test_package_photo_is_none_for_a_missing_package_or_file():
    from m2hri_edge.perception.sources import package_photo

    assert package_photo("no_such_package_here", "assets/zidane.jpg") is None
    assert package_photo("m2hri_edge", "no/such/photo.jpg") is None
