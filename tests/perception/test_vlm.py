"""The vision-language backend through the real transformers loading and generation path."""

from __future__ import annotations

import numpy as np
import pytest

from m2hri_edge.perception.fusion import Perception
from m2hri_edge.perception.vlm import SceneDescriber, TransformersVLM, VisionError, clean_description


@pytest.fixture(scope="module")
def vlm(tiny_vlm_dir):
    return TransformersVLM(tiny_vlm_dir, max_new_tokens=6)


def test_tiny_llava_loads_and_describes_a_frame(vlm, fixture_image):
    assert isinstance(vlm, SceneDescriber)
    out = vlm.describe(fixture_image("twin_user_facing.png"))
    assert 1 <= out.tokens <= 6
    assert isinstance(out.text, str) and "\n" not in out.text
    assert len(out.first_top) == 5
    assert out.latency_s < 5.0


def test_generation_is_deterministic_and_grounded_in_the_image(vlm, fixture_image):
    face = fixture_image("twin_user_facing.png")
    empty = fixture_image("twin_empty_room.png")
    a, b = vlm.describe(face), vlm.describe(face)
    assert (a.text, a.first_top) == (b.text, b.first_top)
    # random weights say nothing sensible, but a different picture must change what the model predicts
    assert vlm.describe(empty).first_top != a.first_top


def test_prompt_reaches_the_model(vlm, fixture_image):
    face = fixture_image("twin_user_facing.png")
    assert vlm.describe(face, "Who is there?").first_top != vlm.describe(face, "Is anyone waving?").first_top


def test_perception_puts_the_scene_into_the_cues(tiny_vlm_dir, fixture_image, make_config):
    pytest.importorskip("cv2")
    cfg = make_config(
        vision="vlm", vlm_model=str(tiny_vlm_dir), vlm_max_new_tokens=4, vlm_prompt="Who is here?"
    )
    frame = fixture_image("twin_user_facing.png")
    obs = Perception(cfg).observe(1, "participant", "hello", frames={"Nova": frame})
    expected = TransformersVLM(tiny_vlm_dir, max_new_tokens=4).describe(frame, "Who is here?").text
    assert expected  # random weights still write some tokens
    assert obs["Nova"].cues.scene == expected
    assert obs["Nova"].cues.user_facing is True  # the camera cues are kept beside the description
    assert obs["Echo"].cues == type(obs["Echo"].cues)()  # no frame: nothing seen, nothing described


def test_missing_or_broken_model_folder_is_a_clear_error(tmp_path, make_config):
    with pytest.raises(VisionError, match="no config.json"):
        TransformersVLM(tmp_path)
    (tmp_path / "config.json").write_text("{}")
    with pytest.raises(VisionError, match=str(tmp_path)):
        TransformersVLM(tmp_path)
    cfg = make_config(vision="vlm")
    with pytest.raises(VisionError, match="vlm_model"):
        Perception(cfg).observe(1, "u", "hi", frames={"Nova": np.zeros((64, 64, 3), np.uint8)})


def test_clean_description():
    assert clean_description("  a \n person\x00 waves \ufffd ") == "a person waves"
    long = "word " * 100
    assert clean_description(long, 20).endswith("...") and len(clean_description(long, 20)) <= 23
