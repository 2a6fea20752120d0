"""Builders for the controller unit tests: a two-agent config, action bounds, and replayed policies."""

from __future__ import annotations

import json
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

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


def policy(*actions: dict) -> str:
    return json.dumps({"actions": list(actions)})


def say(text: str) -> dict:
    return {"do": "speak", "text": text}
