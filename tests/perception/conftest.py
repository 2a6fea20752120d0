"""Shared fixtures of the perception tests: speech WAVs, configs, real models (skipped if missing)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from m2hri_edge.config import AgentConfig, AppConfig, PerceptionConfig, Personality

SPEECH = Path(__file__).resolve().parents[1] / "fixtures" / "speech"


def model_path(name: str) -> Path:
    """The installed model ``name``, or a skip saying how to install it."""
    from m2hri_edge.model_manager import ModelError, resolve

    try:
        return resolve(name)
    except ModelError as exc:
        pytest.skip(f"model {name} is not installed; run `m2hri models install {name}` ({exc})")


@pytest.fixture(scope="session")
def speech_index() -> dict[str, dict[str, str]]:
    """file name -> {"text", "voice", "wpm"} of the committed espeak-ng WAVs."""
    return json.loads((SPEECH / "index.json").read_text(encoding="utf-8"))


@pytest.fixture(scope="session")
def user_lines(speech_index: dict[str, dict[str, str]]) -> list[tuple[Path, str]]:
    """(wav path, reference text) of the robot-directed user sentences."""
    return [
        (SPEECH / name, meta["text"])
        for name, meta in sorted(speech_index.items())
        if name.startswith("user_")
    ]


@pytest.fixture(scope="session")
def tiny_asr():
    from m2hri_edge.perception.asr import Transcriber

    return Transcriber(model_path("whisper-tiny-en"), threads=2)


@pytest.fixture(scope="session")
def base_asr():
    from m2hri_edge.perception.asr import Transcriber

    return Transcriber(model_path("whisper-base"), threads=2)


@pytest.fixture(scope="session")
def cue_extractor():
    pytest.importorskip("cv2", reason="camera cues need opencv-python-headless<5 (the vision extra)")
    from m2hri_edge.perception.camera import CueExtractor

    return CueExtractor()


@pytest.fixture(scope="session")
def astronaut() -> np.ndarray:
    """scikit-image's astronaut photo (public domain, NASA): one frontal face."""
    data = pytest.importorskip("skimage.data", reason="the face photo comes from scikit-image")
    return np.ascontiguousarray(data.astronaut())


def two_agent_config(**perception: object) -> AppConfig:
    """Two agents facing the user, with ``perception`` overrides."""
    p = Personality(openness=3, conscientiousness=3, extraversion=3, agreeableness=3, neuroticism=3)
    return AppConfig(
        agents=(
            AgentConfig(name="Nova", personality=p, robot_id="nao_a", aliases=("Nova bot",)),
            AgentConfig(name="Echo", personality=p, robot_id="nao_b"),
        ),
        perception=PerceptionConfig(**perception),  # type: ignore[arg-type]
    )
