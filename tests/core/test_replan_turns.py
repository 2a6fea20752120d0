"""scripts/replan_turns.py rebuilds each robot turn's working memory from a transcript."""

from __future__ import annotations

import json

from tests.conftest import load_script


def _load():
    return load_script("replan_turns")


def _policy(agent, turn, text, errors=()):
    actions = [{"name": "speak", "params": {"text": text}}] if text else []
    return {"type": "policy", "turn": turn, "agent": agent,
            "policy": {"agent": agent, "actions": actions, "errors": list(errors)}}


def test_each_turn_sees_what_was_said_before_it_within_the_window(tmp_path):
    p = {"openness": 3, "conscientiousness": 3, "extraversion": 3, "agreeableness": 3, "neuroticism": 5}
    events = [
        {"type": "session_start", "agents": [{"name": "Nova", "personality": p}, {"name": "Orion", "personality": p}]},
        {"type": "user", "turn": 1, "user_id": "ruth", "text": "My cat died."},
        _policy("Nova", 1, "Oh no, I am so sorry."),
        _policy("Orion", 1, "", ["out of character: echo"]),
        {"type": "user", "turn": 2, "user_id": "ruth", "text": "How would you feel?"},
        _policy("Orion", 2, "Sad."),
    ]
    path = tmp_path / "session-1.jsonl"
    path.write_text("\n".join(json.dumps(e) for e in events), encoding="utf-8")
    turns = _load().turns_of(path, window=1)
    assert [(t["agent"], t["turn"]) for t in turns] == [("Nova", 1), ("Orion", 1), ("Orion", 2)]
    assert turns[1]["context"] == ["User: My cat died.", "Nova: Oh no, I am so sorry."]
    assert turns[1]["echoed"] and turns[1]["was"] == "" and turns[1]["others"] == ("Nova",)
    # a window of one user turn: turn 2 no longer holds turn 1
    assert turns[2]["context"] == ["User: How would you feel?"]
    assert turns[2]["user"] == ("ruth", "How would you feel?")
