"""Shared fixtures for the core-loop unit tests: a small action library and a two-agent config."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from m2hri_edge.backends.fakes import HashEmbedder, ReplayChat
from m2hri_edge.config import config_from_dict
from m2hri_edge.planning.actions import ActionLibrary

REPO = Path(__file__).resolve().parents[2]

BOUNDS = {
    "head": {"yaw_rad": (-2.0857, 2.0857), "pitch_rad": (-0.672, 0.5149), "duration_s": (0.2, 5.0)},
    "walk_to": {"x_m": (-1.0, 1.0), "y_m": (-1.0, 1.0), "theta_rad": (-3.1416, 3.1416)},
    "turn": {"angle_rad": (-3.1416, 3.1416)},
}


def two_agents(**sections) -> dict:
    data = {
        "agents": [
            {
                "name": "Nova",
                "robot_id": "nao_a",
                "pose": [0.0, 0.5, 0.0],
                "personality": {
                    "openness": 4,
                    "conscientiousness": 3,
                    "extraversion": 5,
                    "agreeableness": 4,
                    "neuroticism": 2,
                },
            },
            {
                "name": "Orion",
                "robot_id": "nao_b",
                "pose": [0.0, -0.5, 0.0],
                "personality": {
                    "openness": 2,
                    "conscientiousness": 4,
                    "extraversion": 1,
                    "agreeableness": 2,
                    "neuroticism": 3,
                },
            },
        ],
        "llm": {"backend": "replay"},
        "embed": {"backend": "hash"},
        "twin": {"enabled": False},
        "coordinator": {"weights_file": str(REPO / "configs" / "coordinator_weights.toml")},
    }
    for k, v in sections.items():
        data[k] = {**data.get(k, {}), **v}
    return data


@pytest.fixture
def cfg():
    return config_from_dict(two_agents(), "test")


@pytest.fixture
def library() -> ActionLibrary:
    return ActionLibrary(gestures=("nod", "wave", "shrug"), postures=("Stand", "Sit"), bounds=BOUNDS)


@pytest.fixture
def embedder() -> HashEmbedder:
    return HashEmbedder()


def policy(*actions: dict) -> str:
    return json.dumps({"actions": list(actions)})


def say(text: str) -> dict:
    return {"do": "speak", "text": text}


@pytest.fixture
def replay():
    return ReplayChat
