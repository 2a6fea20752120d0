"""A session with the real perception stage: who the memories are recalled for and stored under."""

from __future__ import annotations

import json
from pathlib import Path

from m2hri_edge.backends.fakes import HashEmbedder, ReplayChat
from m2hri_edge.config import config_from_dict
from m2hri_edge.perception import Perception
from m2hri_edge.planning.actions import ActionLibrary
from m2hri_edge.session import Components, build_session

REPO = Path(__file__).resolve().parents[2]
TRAITS = dict.fromkeys(("openness", "conscientiousness", "extraversion", "agreeableness", "neuroticism"), 3)


class SpyMemory:
    """Records whose memories each turn recalls and under whom it stores the turn."""

    def __init__(self) -> None:
        self.recalled_for: list[str] = []
        self.stored_as: list[str] = []

    def recall(self, observation, about_user=False):
        self.recalled_for.append(observation.user_id)
        return []

    def relevance(self, text, statements):
        return [0.0 for _ in statements]

    def remember(self, turn):
        self.stored_as.append(turn.user_id)

    def flush(self, timeout_s=None):
        return True

    def close(self):
        pass


def _session(tmp_path):
    cfg = config_from_dict({
        "agents": [{"name": "Nova", "robot_id": "nao_a", "personality": TRAITS},
                   {"name": "Orion", "robot_id": "nao_b", "personality": TRAITS}],
        "llm": {"backend": "replay"}, "embed": {"backend": "hash"}, "twin": {"enabled": False},
        "perception": {"users": ["Alice", "Bob"]},
        "coordinator": {"weights_file": str(REPO / "configs" / "coordinator_weights.toml"), "use_llm": False},
    }, "test")
    reply = json.dumps({"actions": [{"do": "speak", "text": "I see."}]})
    bounds = {"head": {"yaw_rad": (-2.0, 2.0), "pitch_rad": (-0.6, 0.5), "duration_s": (0.2, 5.0)},
              "walk_to": {"x_m": (-1.0, 1.0), "y_m": (-1.0, 1.0), "theta_rad": (-3.1, 3.1)},
              "turn": {"angle_rad": (-3.1, 3.1)}}
    library = ActionLibrary(gestures=("nod",), postures=("Stand",), bounds=bounds)
    session = build_session(cfg, Components(ReplayChat(default=reply), HashEmbedder(), library),
                            perception=Perception(cfg), transcript_path=tmp_path / "t.jsonl")
    spies = {name: SpyMemory() for name in session.agents}
    for name, agent in session.agents.items():
        agent.memory = spies[name]
    return session, spies


def _users(path: Path) -> list[str]:
    return [r["user_id"] for r in map(json.loads, path.read_text().splitlines()) if r["type"] == "user"]


def test_a_look_alike_line_keeps_the_user_and_their_memories(tmp_path):
    """Issue 25, D10: bob showing a photo of Alice got Alice's memories and stored his turns as hers."""
    session, spies = _session(tmp_path)
    for line in (
        "Nova, this is Alice on the photo.",
        "Nova, what do you think of her?",
        "I'm Italian, Nova.",
    ):
        result = session.turn(line, user_id="bob")
        assert {o.user_id for o in result.observations.values()} == {"bob"}
    session.close()
    assert _users(tmp_path / "t.jsonl") == ["bob"] * 3
    for spy in spies.values():
        assert set(spy.recalled_for) <= {"bob"} and set(spy.stored_as) == {"bob"}


def test_a_clear_introduction_still_changes_the_user(tmp_path):
    session, spies = _session(tmp_path)
    session.turn("Hello Nova, my name is Alice.", user_id="participant")
    session.turn("Nova, what is my favourite colour?", user_id="participant")
    session.close()
    assert _users(tmp_path / "t.jsonl") == ["alice", "alice"]
    assert set(spies["Nova"].stored_as) == {"alice"}
