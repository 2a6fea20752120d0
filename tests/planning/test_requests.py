"""Requested library actions: found in the user's words, placed in the policy before the model's words."""

from __future__ import annotations

import math

import pytest

from m2hri_edge.backends.fakes import HashEmbedder, ReplayChat
from m2hri_edge.config import Personality, PlannerConfig, config_from_dict
from m2hri_edge.planning.actions import ActionLibrary
from m2hri_edge.planning.planner import Planner, PlanRequest
from m2hri_edge.planning.requests import describe, find_requests, place, requests_for
from m2hri_edge.session import Components, build_session
from m2hri_edge.types import Action, Observation
from tests.helpers import policy, say, two_agents

NAMES = {"Nova": ("Nova",), "Orion": ("Orion",)}
NOVA = Personality(openness=4, conscientiousness=3, extraversion=5, agreeableness=4, neuroticism=2)
ORION = Personality(openness=2, conscientiousness=4, extraversion=1, agreeableness=2, neuroticism=3)


@pytest.fixture(scope="module")
def twin_library() -> ActionLibrary:
    return ActionLibrary.from_twin()


def asked(text: str, library: ActionLibrary) -> list[tuple[str, object, tuple[str, ...]]]:
    out = []
    for r in find_requests(text, library, NAMES):
        key = (r.action.params.get("name", r.action.name) if r.action.name in ("gesture", "posture")
               else r.action.name)
        out.append((r.action.name, key, r.agents))
    return out


# (what the user says, the (kind, name) asked of whom); ASR spellings of the names included
REQUESTS = [
    ("Nover, can you show me a wave?", [("gesture", "wave", ("Nova",))]),
    ("Orion, do a shrug for me.", [("gesture", "shrug", ("Orion",))]),
    ("Orian, please bow.", [("gesture", "bow", ("Orion",))]),
    ("Nova, nod.", [("gesture", "nod", ("Nova",))]),
    ("Nova, shake your head.", [("gesture", "shake_head", ("Nova",))]),
    ("Orion, could you point to your left?", [("gesture", "point_left", ("Orion",))]),
    ("Nova, point to the right please.", [("gesture", "point_right", ("Nova",))]),
    ("Orion, can you celebrate with me?", [("gesture", "celebrate", ("Orion",))]),
    ("Nova, I'd love to see you cheer!", [("gesture", "cheer", ("Nova",))]),
    ("Orion, would you sit down?", [("posture", "Sit", ("Orion",))]),
    ("Nova, take a seat.", [("posture", "Sit", ("Nova",))]),
    ("Orion, stand up please.", [("posture", "StandInit", ("Orion",))]),
    ("Nova, let's see you look around the room.", [("gesture", "look_around", ("Nova",))]),
    ("Orion, wave goodbye to everyone.", [("gesture", "wave", ("Orion",))]),
    ("Novah, give me a hug!", [("gesture", "open_arms", ("Nova",))]),
    ("Orion, put your hands on your hips.", [("gesture", "hands_on_hips", ("Orion",))]),
    ("Nova, look to your left.", [("head", "head", ("Nova",))]),
    ("Orion, look up.", [("head", "head", ("Orion",))]),
    ("Nova, turn around!", [("turn", "turn", ("Nova",))]),
    ("Orion, turn to the right.", [("turn", "turn", ("Orion",))]),
    ("Nova, walk two steps forward please.", [("walk_to", "walk_to", ("Nova",))]),
    ("Orion, come closer.", [("walk_to", "walk_to", ("Orion",))]),
    ("Nova, take three steps back.", [("walk_to", "walk_to", ("Nova",))]),
    ("Can Orion bow?", [("gesture", "bow", ("Orion",))]),
    ("Why don't you sit down, Orion?", [("posture", "Sit", ("Orion",))]),
    ("Orion, would you mind waving at my friend?", [("gesture", "wave", ("Orion",))]),
    ("Nova, go ahead and crouch.", [("posture", "Crouch", ("Nova",))]),
    ("Both of you, celebrate!", [("gesture", "celebrate", ("Nova", "Orion"))]),
    ("Can you both bow to our guests?", [("gesture", "bow", ("Nova", "Orion"))]),
    ("Hi Nova! Can you wave?", [("gesture", "wave", ("Nova",))]),
    ("Orion, can you stand up and then wave?",
     [("posture", "StandInit", ("Orion",)), ("gesture", "wave", ("Orion",))]),
    ("Nova, wave. Orion, bow.", [("gesture", "wave", ("Nova",)), ("gesture", "bow", ("Orion",))]),
    ("Can you wave?", [("gesture", "wave", ())]),
    ("Nova, show me how you think for a moment.", []),
]
NOT_REQUESTS = [
    "Nova, nod if you agree.",
    "Don't sit down, Nova.",
    "I'd like to sit down.",
    "Thanks for waving, Orion!",
    "Can you tell me about the bow of a ship?",
    "Orion, what do you like to do on weekends?",
    "Nova, cheer me up.",
    "I waved at my neighbour this morning.",
    "Nova, do you understand me?",
    "Orion, I can't stand rainy days.",
    "Nova, what's your point of view?",
    "Did you see the waves at the beach, Orion?",
    "Orion, don't turn around.",
    "Nova, when you wave it looks funny.",
]


@pytest.mark.parametrize(("text", "expected"), REQUESTS)
def test_requests_are_found_with_whom_they_are_for(text, expected, twin_library):
    assert asked(text, twin_library) == expected


@pytest.mark.parametrize("text", NOT_REQUESTS)
def test_words_that_request_nothing(text, twin_library):
    assert asked(text, twin_library) == []


def test_parameters_follow_the_words_and_stay_in_bounds(twin_library):
    def one(text):
        (r,) = find_requests(text, twin_library, NAMES)
        return dict(r.action.params)

    assert one("Nova, walk two steps forward.") == pytest.approx({"x_m": 0.2, "y_m": 0.0, "theta_rad": 0.0})
    assert one("Nova, step back.")["x_m"] < 0
    assert one("Nova, walk 9 meters forward.")["x_m"] == twin_library.bounds["walk_to"]["x_m"][1]
    assert one("Nova, walk to the left.")["y_m"] > 0
    assert one("Orion, turn left.")["angle_rad"] == pytest.approx(math.pi / 2)
    assert one("Orion, turn 45 degrees to the right.")["angle_rad"] == pytest.approx(-math.pi / 4)
    assert one("Orion, look right.")["yaw_rad"] < 0 and one("Orion, look down.")["pitch_rad"] > 0


def test_only_actions_the_library_has_are_requested(library):
    # the small library has no bow and no head action
    assert asked("Nova, please bow.", library) == []
    assert asked("Nova, please wave.", library) == [("gesture", "wave", ("Nova",))]


def test_unnamed_requests_go_to_the_selected_robots(twin_library):
    requests = find_requests("Can you wave?", twin_library, NAMES)
    assert [a.params["name"] for a in requests_for("Orion", requests, ("Orion",))] == ["wave"]
    assert requests_for("Nova", requests, ("Orion",)) == ()
    named = find_requests("Nova, bow.", twin_library, NAMES)
    assert requests_for("Orion", named, ("Nova", "Orion")) == ()


def test_a_robot_that_must_stand_first_gets_the_posture_the_twin_names():
    wave = Action("gesture", {"name": "wave"})
    standing: list[Action] = []

    def try_add(done, action):
        if action.name == "posture":
            return None
        return None if any(a.name == "posture" for a in done) else \
            "gesture wave needs a standing robot; it is in Sit; send posture StandInit first"

    placed, refused, notes = place([wave], try_add)
    assert placed == (Action("posture", {"name": "StandInit"}), wave) and refused == () and not standing
    placed, refused, notes = place([wave], lambda done, a: "out of reach")
    assert placed == () and refused == (wave,) and "out of reach" in notes[0]


def test_describe_says_what_the_robot_is_doing():
    assert describe(Action("gesture", {"name": "wave"})) == "waving"
    assert describe(Action("gesture", {"name": "nod"})) == "nodding"
    assert describe(Action("posture", {"name": "StandInit"})) == "standing up"
    assert describe(Action("turn", {"angle_rad": 3.1})) == "turning around"


# -- in the planner ----------------------------------------------------------------------------------


def plan_request(text, requested):
    return PlanRequest(Observation("Orion", 1, "alex", text), (), "", ("Nova",), requested=tuple(requested))


def test_the_requested_action_is_performed_whatever_the_model_writes(library):
    shrug = Action("gesture", {"name": "shrug"})
    chat = ReplayChat([policy(say("I'm sorry, but I don't have any specific plans for you."))])
    planner = Planner(chat, library, PlannerConfig(), n_ctx=2048, max_tokens=200)
    p = planner.plan("Orion", ORION, plan_request("Orion, do a shrug for me.", [shrug]))
    assert p.actions[0] == shrug and p.speech
    prompt = chat.calls[0]["messages"][-1].content
    assert "Alex asked you to do it and you are shrugging now." in prompt


def test_the_model_repeating_the_request_does_not_do_it_twice(library):
    wave = Action("gesture", {"name": "wave"})
    chat = ReplayChat([policy({"do": "gesture", "name": "wave"}, {"do": "gesture", "name": "nod"},
                              say("Hi there!"))])
    p = Planner(chat, library, PlannerConfig(), n_ctx=2048, max_tokens=200).plan(
        "Orion", ORION, plan_request("Orion, wave.", [wave]))
    # Orion's personality allows one motion: the requested one
    assert [a.name for a in p.actions] == ["gesture", "speak"] and p.actions[0] == wave


def test_a_refused_request_is_told_to_the_model(library):
    wave = Action("gesture", {"name": "wave"})
    chat = ReplayChat([policy(say("I can't right now."))])
    p = Planner(chat, library, PlannerConfig(), n_ctx=2048, max_tokens=200).plan(
        "Orion", ORION, plan_request("Orion, wave.", [wave]),
        review=lambda actions: ["wave: robot has fallen"])
    assert wave not in p.actions and any("not performed" in e for e in p.errors)
    assert "You cannot do this right now: waving." in chat.calls[0]["messages"][-1].content


def test_streaming_dispatches_the_request_before_the_model_speaks(library):
    wave = Action("gesture", {"name": "wave"})
    order: list[str] = []

    def dispatch(action):
        order.append(action.name)
        return None

    chat = ReplayChat([policy(say("Here is my best wave!"))])
    p = Planner(chat, library, PlannerConfig(), n_ctx=2048, max_tokens=200).plan(
        "Nova", NOVA, plan_request("Nova, wave.", [wave]), dispatch=dispatch)
    assert order == ["gesture", "speak"] and p.actions[0] == wave and not p.fallback


@pytest.mark.parametrize("streamed", [False, True])
def test_a_reply_that_gives_the_user_the_requested_action_is_planned_again(library, streamed):
    nod = Action("gesture", {"name": "nod"})
    chat = ReplayChat([policy(say("I'd appreciate it if you could nod.")), policy(say("There, a firm nod."))])
    planner = Planner(chat, library, PlannerConfig(), n_ctx=2048, max_tokens=200)
    kwargs = {"dispatch": lambda action: None} if streamed else {}
    p = planner.plan("Orion", ORION, plan_request("Orion, I'd like you to nod.", [nod]), **kwargs)
    assert p.actions[0] == nod and p.speech == "There, a firm nod." and len(chat.calls) == 2
    assert "as if the user were doing what you are doing" in chat.calls[1]["messages"][-1].content


@pytest.mark.parametrize("streamed", [False, True])
def test_the_users_part_is_left_out_when_the_model_keeps_writing_it(library, streamed):
    stand = Action("posture", {"name": "Stand"})
    again = policy(say("Thank you for standing up, Alex! Up I go."))
    chat = ReplayChat([again, again, again])
    planner = Planner(chat, library, PlannerConfig(), n_ctx=2048, max_tokens=200)
    kwargs = {"dispatch": lambda action: None} if streamed else {}
    p = planner.plan("Orion", ORION, plan_request("Orion, stand up please.", [stand]), **kwargs)
    assert p.actions[0] == stand and p.speech == "Up I go."


# -- in a session ------------------------------------------------------------------------------------


def test_a_session_performs_what_the_named_robot_was_asked(library):
    cfg = config_from_dict(two_agents(), "test")
    chat = ReplayChat(responder=lambda messages, schema: policy(say("Sure thing.")))
    s = build_session(cfg, Components(chat, HashEmbedder(), library))
    try:
        r = s.turn("Orian, can you show me a shrug?")
        assert [a.agent for a in r.answers] == ["Orion"]
        done = [(agent, a.name, dict(a.params)) for agent, a in s.executor.log]
        assert ("Orion", "gesture", {"name": "shrug"}) in done
        assert not any(agent == "Nova" for agent, _, _ in done)
    finally:
        s.close()


@pytest.mark.parametrize(("speech", "found"), [
    ("Orion cheers for our teams!", ["own_name"]),
    ("Yes! Orion is ready.", ["own_name"]),
    ("I cheer for our team!", []),
    ("Orion, you cheer too!", []),  # a vocative to the other robot is not the speaker's name here
    ("Nova cheers with me.", []),  # the other robot
])
def test_a_robot_speaking_of_itself_by_name_is_found(speech, found):
    from m2hri_edge.planning.speech import speaks_of_itself

    assert speaks_of_itself(speech, "Orion") == found


@pytest.mark.parametrize("streamed", [False, True])
def test_a_reply_that_speaks_of_the_robot_by_its_name_is_planned_again(library, streamed):
    cheer = Action("gesture", {"name": "cheer"})
    chat = ReplayChat([policy(say("Orion cheers for our teams!")), policy(say("Go, team!"))])
    planner = Planner(chat, library, PlannerConfig(), n_ctx=2048, max_tokens=200)
    kwargs = {"dispatch": lambda action: None} if streamed else {}
    p = planner.plan("Orion", ORION, plan_request("Orion, cheer for our team!", [cheer]), **kwargs)
    assert p.actions[0] == cheer and p.speech == "Go, team!"
    assert "speaking of yourself by name" in chat.calls[1]["messages"][-1].content
