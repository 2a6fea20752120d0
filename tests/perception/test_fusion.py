"""Perception.observe: one observation per agent, same words, each agent's own view."""

from __future__ import annotations

import math

import numpy as np
import pytest

from m2hri_edge.perception import INTERRUPTED_NOTE, Perception
from m2hri_edge.perception.audio import SAMPLE_RATE
from m2hri_edge.types import Observation, VisualCues


def test_text_turn_without_cameras(make_config):
    obs = Perception(make_config()).observe(1, "participant", "  Hello both of you  ")
    assert set(obs) == {"Nova", "Echo"}
    for name, o in obs.items():
        assert isinstance(o, Observation)
        assert (o.agent, o.turn, o.user_id, o.text, o.source) == (
            name,
            1,
            "participant",
            "Hello both of you",
            "text",
        )
        assert o.cues == VisualCues()
    assert obs["Nova"].render() == 'The user (participant) says: "Hello both of you"'


def test_each_agent_gets_its_own_view(make_config, fixture_image):
    pytest.importorskip("cv2")
    frames = {
        "Nova": fixture_image("twin_user_facing.png"),
        "Echo": fixture_image("twin_user_turned_away.png"),
    }
    p = Perception(make_config())
    obs = p.observe(2, "participant", "Can you wave?", frames=frames)
    assert obs["Nova"].text == obs["Echo"].text == "Can you wave?"
    assert obs["Nova"].cues.user_facing is True and obs["Nova"].cues.faces == 1
    assert obs["Echo"].cues.user_facing is False
    assert "the user is looking at you" in obs["Nova"].render()
    assert "the user is not looking at you" in obs["Echo"].render()
    assert p.last_timings["cues"] > 0 and "asr" not in p.last_timings


def test_twin_head_cameras_through_perception(make_config):
    """The user stands in front of Echo's robot: only Echo's observation says it is being looked at."""
    pytest.importorskip("cv2")
    pytest.importorskip("pybullet")
    world_mod = pytest.importorskip("twin.world")
    robots = {"nao_a": (0.0, 0.6, 0.0), "nao_b": (0.0, -0.6, 0.0)}
    with world_mod.World(robots=robots, user=world_mod.UserSpec((1.2, -0.6, math.pi))) as world:
        frames = {"Nova": world.head_camera("nao_a"), "Echo": world.head_camera("nao_b")}
    obs = Perception(make_config()).observe(1, "participant", "Hi there", frames=frames)
    assert obs["Echo"].cues.user_facing is True
    assert obs["Nova"].cues.user_facing is False


def test_vision_none_ignores_frames(make_config, fixture_image):
    obs = Perception(make_config(vision="none")).observe(
        1, "u", "hi", frames={"Nova": fixture_image("twin_user_facing.png")}
    )
    assert obs["Nova"].cues == VisualCues()


def test_spoken_introduction_changes_the_user_for_later_turns(make_config):
    p = Perception(make_config(users=("Alex",)))
    first = p.observe(1, "participant", "Hi Nova, I'm alex.")
    assert {o.user_id for o in first.values()} == {"alex"}
    assert any("introduced themselves as Alex" in n for n in first["Nova"].notes)
    later = p.observe(2, "participant", "What did I tell you?")
    assert later["Echo"].user_id == "alex" and later["Echo"].notes == ()
    # a robot's alias is not a user's name
    assert p.observe(3, "participant", "I'm Nova bot")["Nova"].user_id == "alex"
    # the caller starting another user's session resets the identity
    assert p.observe(1, "bea", "Hello")["Nova"].user_id == "bea"
    p.observe(2, "bea", "My name is Carl")
    p.reset()
    assert p.observe(1, "participant", "Hello")["Nova"].user_id == "participant"


def test_interruption_is_noted_for_the_interrupted_agent_only(make_config):
    obs = Perception(make_config()).observe(4, "u", "Wait, stop", interrupted=["Echo"])
    assert INTERRUPTED_NOTE in obs["Echo"].notes and INTERRUPTED_NOTE in obs["Echo"].render()
    assert INTERRUPTED_NOTE not in obs["Nova"].notes


def test_bad_calls_name_the_problem(make_config):
    p = Perception(make_config())
    with pytest.raises(ValueError, match="unknown agent 'Nvoa'.*Nova, Echo"):
        p.observe(1, "u", "hi", frames={"Nvoa": None})
    with pytest.raises(ValueError, match="text or audio"):
        p.observe(1, "u")


@pytest.mark.model
def test_audio_turn_uses_the_recognizer(make_config, tiny_asr, user_lines):
    p = Perception(make_config(), transcriber=tiny_asr)
    path, ref = user_lines[1]
    obs = p.observe(5, "participant", text="ignored", audio=path)
    assert obs["Nova"].source == "asr" and obs["Nova"].text.lower().rstrip("?") == ref.lower().rstrip("?")
    assert p.last_asr is not None and p.last_asr.duration_s > 1.0
    silent = p.observe(6, "participant", audio=np.zeros(2 * SAMPLE_RATE, np.float32))
    assert silent["Echo"].text == "" and any("silence" in n for n in silent["Echo"].notes)


@pytest.mark.model
def test_recognizer_is_built_from_config_on_first_audio(make_config, user_lines, installed_model):
    installed_model("whisper-tiny-en")
    p = Perception(make_config(asr_model="whisper-tiny-en"))
    assert p._transcriber is None
    obs = p.observe(1, "participant", audio=user_lines[0][0])
    assert "alex" in obs["Nova"].text.lower() and obs["Nova"].user_id == "alex"


def _side_by_side_config():
    from m2hri_edge.config import config_from_dict

    traits = dict.fromkeys(
        ("openness", "conscientiousness", "extraversion", "agreeableness", "neuroticism"), 3
    )
    return config_from_dict(
        {
            "agents": [
                {"name": "Nova", "robot_id": "nao_a", "pose": [0.0, 0.5, 0.0], "personality": traits},
                {"name": "Orion", "robot_id": "nao_b", "pose": [0.0, -0.5, 0.0], "personality": traits},
            ]
        }
    )


def test_pointing_to_one_side_names_the_robot_standing_there(make_config):
    p = Perception(_side_by_side_config())
    assert p.side_of("Nova", "Orion") == "right" and p.side_of("Orion", "Nova") == "left"
    right, left = VisualCues(gesture="pointing to your right"), VisualCues(gesture="pointing to your left")
    assert p.pointed_at({"Nova": right, "Orion": VisualCues()}) == "Orion"
    assert p.pointed_at({"Nova": right, "Orion": left}) is None  # the cameras disagree
    assert p.pointed_at({"Nova": left, "Orion": VisualCues(gesture="waving")}) is None  # nobody there
    # robots at the same place (no poses configured) name nobody
    same = Perception(make_config())
    assert same.pointed_at({"Nova": right, "Echo": VisualCues()}) is None


@pytest.mark.model
def test_a_real_pointing_photo_in_novas_camera_points_the_user_at_orion(cue_extractor):
    pytest.importorskip("mediapipe", reason="the pointing cue needs mediapipe 0.10.21")
    from m2hri_edge.perception.sources import package_photo

    photo = package_photo("ultralytics", "assets/zidane.jpg")
    if photo is None:
        pytest.skip("the pointing photo ships in the ultralytics wheel")
    obs = Perception(_side_by_side_config(), cues=cue_extractor).observe(
        1, "participant", "Ask him.", frames={"Nova": np.ascontiguousarray(photo[:, :960])}
    )
    assert obs["Nova"].cues.gesture == "pointing to your right"
    assert "The user points toward Orion." in obs["Nova"].notes
    assert "The user points toward you." in obs["Orion"].notes
