"""The reply checker on small hand-made transcripts: each check fires on the failure it names and stays quiet
on the correct reply next to it; bad input is an error naming the file (exit 2, no traceback)."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path

import pytest

from m2hri_edge.cli import main
from m2hri_edge.study.dialogue import TranscriptError, load_dialogue
from m2hri_edge.study.replies import check_dialogues, load_labels, score

AGENTS = ("Nova", "Orion")
# one session: [(user_id, user text, [(robot, speech, [gesture or posture names])...]), ...]
Session = Sequence[tuple[str, str, Sequence[tuple[str, str, Sequence[str]]]]]


def write_transcript(path: Path, *sessions: Session, failed: Sequence[tuple[int, str, str]] = ()) -> Path:
    records: list[dict] = []
    turn = 0
    for session in sessions:
        records.append({"type": "session_start", "turn": turn, "agents": [{"name": a} for a in AGENTS]})
        for user_id, text, replies in session:
            turn += 1
            records.append({"type": "user", "turn": turn, "text": text, "user_id": user_id})
            for agent, speech, motions in replies:
                actions = [{"name": "speak", "params": {"text": speech}}] if speech else []
                for m in motions:
                    kind = "posture" if m[0].isupper() else "head" if m == "head" else "gesture"
                    actions.append({"name": kind, "params": {} if kind == "head" else {"name": m}})
                records.append(
                    {
                        "type": "policy",
                        "turn": turn,
                        "agent": agent,
                        "policy": {"agent": agent, "actions": actions},
                    }
                )
    for turn_no, agent, gesture in failed:
        records.append({"type": "execution", "turn": turn_no, "agent": agent, "cue": False,
                        "result": {"agent": agent, "action": {"name": "gesture", "params": {"name": gesture}},
                                   "ok": False}})
    path.write_text("\n".join(json.dumps(r) for r in records) + "\n", encoding="utf-8")
    return path


def flagged(path: Path, check: str) -> list[tuple[int, str]]:
    results = check_dialogues([load_dialogue(path)], checks=(check,))
    return [(f.line.turn, f.line.agent) for f in results[check].findings]


def test_a_request_to_a_misspelt_robot_is_checked_against_what_that_robot_did(tmp_path: Path) -> None:
    path = write_transcript(tmp_path / "t.jsonl", [
        ("alex", "Hi both!", [("Nova", "Hello!", []), ("Orion", "Hello.", [])]),
        ("alex", "Nover, can you show me a wave?", [("Nova", "Hello, Alex!", [])]),
        ("alex", "Orian, give us a bow please.", [("Orion", "Of course.", ["bow"])]),
        ("alex", "Orion, sit down for a moment.", [("Orion", "Sure.", ["Sit"])]),
        ("alex", "Nova, look up at the ceiling.", [("Orion", "The ceiling is white.", [])]),
        ("alex", "I saw a man wave at a bus.", [("Nova", "Funny!", [])]),
        ("alex", "Nova, nod if you agree.", [("Nova", "I agree.", [])]),
        ("alex", "Nova, don't wave at me.", [("Nova", "Fine.", [])]),
        ("alex", "Can you nod, Orien?", [("Orion", "Sure.", [])]),
        ("alex", "Nova, wave goodbye to Orion.", [("Nova", "Bye, Orion!", ["wave"])]),
    ])
    # turn 2: no wave; turn 5: Nova, who was asked, said
    # nothing; turn 9: no nod; the rest were done or no request
    assert flagged(path, "request_compliance") == [(2, "Nova"), (5, "Nova"), (9, "Orion")]
    result = check_dialogues([load_dialogue(path)], checks=("request_compliance",))["request_compliance"]
    assert result.checked == 6  # Orion, only spoken of in turn 10, was asked nothing


def test_a_gesture_the_twin_refused_is_not_counted_as_performed(tmp_path: Path) -> None:
    path = write_transcript(tmp_path / "t.jsonl", [
        ("alex", "Nova, please wave.", [("Nova", "Here you go!", ["wave"])]),
    ], failed=[(1, "Nova", "wave")])
    assert flagged(path, "request_compliance") == [(1, "Nova")]


def test_the_users_facts_told_as_the_robots_own_or_the_user_in_the_third_person(tmp_path: Path) -> None:
    path = write_transcript(tmp_path / "t.jsonl", [
        ("marta", "Hi, I'm Marta. My cat is called Mochi.", [("Nova", "Hello Marta!", [])]),
        ("marta", "For dessert I always go for baklava.", [("Nova", "Yum, you have good taste.", [])]),
    ], [
        ("marta", "What's my cat called?", [("Nova", "Yes, my cat is called Mochi.", []),
                                             ("Orion", "Your cat is called Mochi.", [])]),
        ("marta", "Which dessert do I pick?", [("Nova", "I always go for baklava!", []),
                                                ("Orion", "I remember you pick baklava.", [])]),
        ("marta", "Who is my favourite writer?", [("Nova", "Marta thinks Pratchett is great.", []),
                                                   ("Orion", "Marta, I do not know.", [])]),
    ])
    assert flagged(path, "perspective") == [(3, "Nova"), (4, "Nova"), (5, "Nova")]


def test_a_question_about_a_stated_fact_needs_the_fact_said_to_the_user_as_theirs(tmp_path: Path) -> None:
    path = write_transcript(
        tmp_path / "t.jsonl",
        [
            ("tomas", "I'm Tomas. I grew up in Lisbon.", [("Nova", "How lovely!", [])]),
        ],
        [
            (
                "tomas",
                "Where did I grow up?",
                [
                    ("Nova", "Wow, I've never been to Porto before.", []),
                    ("Orion", "You grew up in Lisbon.", []),
                ],
            ),
            (
                "tomas",
                "Do you remember where I grew up?",
                [("Nova", "I love Lisbon, it is a lovely city.", []), ("Orion", "In Lisbon, Tomas.", [])],
            ),
            (
                "tomas",
                "Where did I grow up, again?",
                [("Nova", "Lisbon!", []), ("Orion", "He grew up in Lisbon, Nova.", [])],
            ),
            ("tomas", "What do you like to do?", [("Nova", "I like painting.", [])]),
        ],
    )
    # turn 3: Lisbon as the robot's own love; turn 4: told to Orion
    assert flagged(path, "answers") == [(2, "Nova"), (3, "Nova"), (4, "Orion")]
    result = check_dialogues([load_dialogue(path)], checks=("answers",))["answers"]
    assert result.checked == 6  # the last question is about no stated fact


def test_non_sequiturs_greetings_goodbyes_self_naming_and_needless_apologies(tmp_path: Path) -> None:
    path = write_transcript(
        tmp_path / "t.jsonl",
        [
            ("alex", "Hi Nova! Nice to meet you.", [("Nova", "Hello, Alex!", [])]),
            ("alex", "Orion, what do you do on weekends?", [("Orion", "Hello Alex! I read.", [])]),
            (
                "alex",
                "What do you both think about painting?",
                [("Nova", "Hello Alex! Painting is fun.", []), ("Orion", "Goodbye, it is messy.", [])],
            ),
            ("alex", "Orion, do you agree with Nova?", [("Orion", "Thanks, Orion, I agree.", [])]),
            (
                "alex",
                "Do you like music?",
                [("Nova", "I'm sorry, but I don't remember anything about Alex.", [])],
            ),
            (
                "alex",
                "Thanks, everyone. See you tomorrow!",
                [("Nova", "See you tomorrow!", []), ("Orion", "Good evening, Nova!", [])],
            ),
        ],
    )
    # turn 2 is Orion's first line: its greeting opens its part; turn 6 answers the user's goodbye
    assert flagged(path, "non_sequitur") == [
        (3, "Nova"),
        (3, "Orion"),
        (4, "Orion"),
        (5, "Nova"),
        (6, "Orion"),
    ]


def test_persona_leaks_descriptors_the_assistant_voice_and_the_worked_example(tmp_path: Path) -> None:
    path = write_transcript(tmp_path / "t.jsonl", [
        ("alex", "How do you spend your birthday?", [
            ("Nova", "As Nova, I'm an outgoing, talkative, energetic robot. I'm here to assist you!", []),
            ("Orion", "Quietly, with a book.", [])]),
        ("alex", "What about holidays?", [("Nova", "Ooh, imagine a giant sunflower across one wall!", []),
                                          ("Orion", "I am extremely reserved about that.", [])]),
        ("alex", "And you, Nova?", [("Nova", "I'm outgoing, so a party with friends!", [])]),
    ])
    assert flagged(path, "persona_leak") == [(1, "Nova"), (2, "Nova"), (2, "Orion")]


def test_near_copies_of_earlier_lines_of_the_same_session(tmp_path: Path) -> None:
    path = write_transcript(tmp_path / "t.jsonl", [
        ("alex", "Hi!", [("Nova", "Hello there, it is so nice to meet you!", [])]),
        ("alex", "How are you?", [("Orion", "Hello there, it is so nice to meet you.", []),
                                  ("Nova", "I am fine, thank you for asking.", [])]),
        ("alex", "Good.", [("Nova", "Great.", [])]),
    ], [
        ("alex", "Hi again!", [("Nova", "Hello there, it is so nice to meet you!", [])]),
    ])
    # a new session starts afresh; short lines are not compared
    assert flagged(path, "repetition") == [(2, "Orion")]


def test_precision_and_recall_against_labels(tmp_path: Path) -> None:
    path = write_transcript(tmp_path / "t.jsonl", [
        ("alex", "Nova, please wave.", [("Nova", "Sure.", [])]),
        ("alex", "Orion, please bow.", [("Orion", "Sure.", ["bow"])]),
    ])
    labels = tmp_path / "labels.jsonl"
    labels.write_text(
        json.dumps({"file": "t.jsonl", "turn": 1, "agent": "Nova", "fire": ["request_compliance"]})
        + "\n"
        + json.dumps({"file": "t.jsonl", "turn": 2, "agent": "Orion", "fire": []})
        + "\n"
    )
    scores = score(check_dialogues([load_dialogue(path)]), load_labels(labels))
    assert scores["request_compliance"]["precision"] == 1.0
    assert scores["request_compliance"]["recall"] == 1.0
    assert scores["repetition"]["precision"] is None


@pytest.mark.parametrize("content, why", [
    (None, "bad.jsonl: no such file"),
    ("not json at all\n", "bad.jsonl: line 1: not JSON"),
    ('{"a": 1}\n', "line 1: the transcript record lacks 'type'"),
    ('{"type": "user", "turn": 1, "text": "hi"}\n', "not a session transcript"),
])
def test_bad_input_is_an_error_naming_the_file(tmp_path: Path, content: str | None, why: str,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    path = tmp_path / "bad.jsonl"
    if content is not None:
        path.write_text(content, encoding="utf-8")
    with pytest.raises(TranscriptError, match=why):
        load_dialogue(path)
    assert main(["eval", "replies", str(path)]) == 2
    err = capsys.readouterr().err
    assert str(path) in err and why in err and "Traceback" not in err


def test_the_command_prints_rates_and_writes_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    path = write_transcript(tmp_path / "t.jsonl", [
        ("alex", "Nover, can you show me a wave?", [("Nova", "Hello, Alex!", [])]),
    ])
    out_json = tmp_path / "figures.json"
    assert main(["eval", "replies", str(path), "--json", str(out_json)]) == 0
    assert "request_compliance" in capsys.readouterr().out
    figures = json.loads(out_json.read_text())
    assert figures["checks"]["request_compliance"] == {
        "checked": 1, "flagged": 1, "rate": 1.0,
        "lines": [{"file": "t.jsonl", "turn": 1, "agent": "Nova", "speech": "Hello, Alex!",
                   "reason": "asked to 'wave'; performed no motion"}]}


@pytest.mark.parametrize(("speech", "asked", "gives"), [
    ("I'd appreciate it if you could nod.", "Orion, I'd like you to nod.", "you could nod"),
    ("Thank you for standing up, Greta!", "Nova, stand up please.", "thank you for standing"),
    ("Wow! I can't wait to see you celebrate.", "Nova, let me see you celebrate.", "you celebrate"),
    ("I'm glad you're nodding.", "Noah, please nod.", "you're nodding"),
    ("I'd love to see Greta wave!", "Nova, show me a wave.", "greta wave"),
    # the robot is the one doing it
    ("Sure, I'll wave for you!", "Nova, can you wave?", ""),
    ("I'm showing you a wave.", "Orion, show me a wave!", ""),
    ("Of course! I'm nodding, as you asked.", "Orion, can you nod for me?", ""),
    ("Would you like me to bow again?", "Orion, please bow.", ""),
    ("Thanks for asking! Here is my bow.", "Orion, please bow.", ""),
    ("I bow to you, Greta.", "Orion, please bow.", ""),
])
def test_a_robot_that_gives_the_user_the_requested_action_is_found(speech, asked, gives):
    from m2hri_edge.study.reply_requests import _requested_keys, gives_user_the_action

    assert gives_user_the_action(speech, _requested_keys(asked), ["greta"]) == gives


def test_a_robot_naming_itself_as_the_subject_is_a_non_sequitur():
    from m2hri_edge.study.dialogue import RobotLine
    from m2hri_edge.study.reply_checks import _calls_itself

    assert _calls_itself(RobotLine("f", 1, 3, "Orion", "Orion cheers for our teams!"))
    assert _calls_itself(RobotLine("f", 1, 3, "Orion", "Well. Orion thinks so."))
    assert not _calls_itself(RobotLine("f", 1, 3, "Orion", "Nova cheers for our team!"))
    assert not _calls_itself(RobotLine("f", 1, 3, "Orion", "I'm Orion's friend's friend."))
