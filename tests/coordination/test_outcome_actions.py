"""The session acts on wait / unclear / to_group (coordinator.outcomes): fakes, and the real Coordinator."""

from __future__ import annotations

import json

import pytest

from m2hri_edge.backends.fakes import HashEmbedder, ReplayChat
from m2hri_edge.config import config_from_dict
from m2hri_edge.coordination import outcomes
from m2hri_edge.coordination.scoring import ScoreModel
from m2hri_edge.session import Components, build_session
from m2hri_edge.types import AgentScore, Decision
from tests.helpers import two_agents


def _decision(outcome: str, selected: tuple[str, ...], standby: tuple[str, ...] = ()) -> Decision:
    scores = (
        AgentScore("Nova", 0.9, "Nova" in selected, ""),
        AgentScore("Orion", 0.7, "Orion" in selected, ""),
    )
    return Decision(
        1, selected, scores, "model", 0.5, 0.0, outcome=outcome, standby=standby, outcome_reason="why"
    )


def test_the_waiting_robot_answers_only_when_the_other_one_did_nothing() -> None:
    wait = _decision("wait", ("Nova",), ("Orion",))
    assert outcomes.before_answers(wait, True) is None
    quiet = outcomes.after_answers(wait, True, {"Nova": False})
    assert quiet is not None and quiet.kind == "answer_instead" and quiet.agent == "Orion"
    assert "Nova said nothing" in quiet.reason
    spoke = outcomes.after_answers(wait, True, {"Nova": True})
    assert spoke is not None and spoke.kind == "stood_by" and "Nova answered" in spoke.reason
    assert outcomes.after_answers(wait, False, {"Nova": False}) is None  # the switch off


def test_unclear_looks_at_the_user_and_to_group_names_the_order() -> None:
    look = outcomes.before_answers(_decision("unclear", (), ("Nova",)), True)
    assert look is not None and look.agent == "Nova" and look.action == outcomes.LOOK_AT_USER
    group = outcomes.before_answers(_decision("to_group", ("Orion", "Nova")), True)
    assert group is not None and group.order == ("Orion", "Nova") and "Orion answers first" in group.reason
    assert outcomes.before_answers(_decision("answer", ("Nova",)), True) is None
    assert outcomes.before_answers(_decision("unclear", (), ("Nova",)), False) is None


def _responder(silent: set[str]):
    """Each agent says its own line (distinct: the planner drops an echo), except those in ``silent``."""

    def respond(messages, schema):
        if schema is None:
            return "??"
        name = messages[0].content.split(",", 1)[0].removeprefix("You are ")
        said = (
            "Nova here: the garden tour starts at ten" if name == "Nova" else "Orion here, rain is due later"
        )
        actions = [] if name in silent else [{"do": "speak", "text": said}]
        return json.dumps({"actions": actions})

    return respond


@pytest.fixture
def make(tmp_path, library):
    sessions = []

    def build(model: ScoreModel, silent: frozenset[str] = frozenset(), on: bool = True):
        cfg = config_from_dict(
            two_agents(coordinator={"outcomes": on, "wait_ratio": 0.6, "unclear_margin": 0.1}), "test"
        )
        events: list[tuple[str, dict]] = []
        s = build_session(
            cfg,
            Components(ReplayChat(responder=_responder(set(silent))), HashEmbedder(), library),
            transcript_path=tmp_path / f"t{len(sessions)}.jsonl",
        )
        s.on_event = lambda kind, payload: events.append((kind, payload))  # what the console hub receives
        s.coordinator.model = model  # the real Coordinator decides, with these weights
        sessions.append(s)
        return s, events

    yield build
    for s in sessions:
        s.close()


# Nova's volunteer feature is +1, Orion's -1: Orion's share is e^-0.3 = 0.74 of Nova's (>= wait_ratio 0.6)
CLOSE = ScoreModel({}, 3.0, {"volunteer": 0.15}, 0.5)


def test_through_the_real_coordinator_the_waiting_robot_answers_when_the_first_says_nothing(make) -> None:
    s, events = make(CLOSE, silent=frozenset({"Nova"}))
    r = s.turn("what is on today?")
    assert (
        r.decision.outcome == "wait" and r.decision.selected == ("Nova",) and r.decision.standby == ("Orion",)
    )
    assert r.speakers == ("Orion",)  # Nova planned nothing, so Orion answered
    steps = [p for k, p in events if k == "outcome"]
    assert [(p["step"], p["agent"]) for p in steps] == [("answer_instead", "Orion")]
    assert "Nova said nothing" in steps[0]["reason"]
    assert s.working_memory.lines()[-1].startswith("Orion: Orion here")


def test_through_the_real_coordinator_the_waiting_robot_stays_quiet_when_the_first_answers(make) -> None:
    s, events = make(CLOSE)
    r = s.turn("what is on today?")
    assert r.decision.outcome == "wait" and r.speakers == ("Nova",)
    assert [p["step"] for k, p in events if k == "outcome"] == ["stood_by"]
    off, off_events = make(CLOSE, silent=frozenset({"Nova"}), on=False)
    assert off.turn("what is on today?").speakers == ()  # outcomes off: nobody stands in
    assert not [k for k, _ in off_events if k == "outcome"]


def test_through_the_real_coordinator_an_unclear_turn_gets_a_look_and_no_words(make) -> None:
    s, events = make(ScoreModel({}, -0.2, {"volunteer": 0.15}, 0.5))  # p = 0.45, within 0.1 of tau
    r = s.turn("hm, I wonder")
    assert r.decision.outcome == "unclear" and r.decision.selected == () and r.answers == []
    [step] = [p for k, p in events if k == "outcome"]
    assert step["step"] == "look" and step["agent"] == "Nova" and "looks at the user" in step["reason"]
    s.actions.join()
    done = [p for k, p in events if k == "execution"]
    assert [(p["agent"], p["result"]["action"]["name"]) for p in done] == [("Nova", "head")]
    assert not any(line.startswith(("Nova:", "Orion:")) for line in s.working_memory.lines())


def test_through_the_real_coordinator_a_group_turn_is_answered_in_order(make) -> None:
    s, events = make(CLOSE)
    r = s.turn("What do you both think?")
    assert r.decision.outcome == "to_group" and r.speakers == r.decision.selected and len(r.speakers) == 2
    [step] = [p for k, p in events if k == "outcome"]
    assert step["order"] == list(r.decision.selected) and f"{r.speakers[0]} answers first" in step["reason"]
