"""Who is speaking: names from spoken introductions, enrolled users, and what is not a name."""

from __future__ import annotations

import pytest

from m2hri_edge.perception.identity import IdentityTracker, find_name, user_slug


@pytest.mark.parametrize(
    "text, name",
    [
        ("Hello robot, my name is Alex.", "Alex"),
        ("hi, my name is alex", "Alex"),
        ("I'm Maria, nice to meet you", "Maria"),
        ("I am Jean-Luc.", "Jean-Luc"),
        ("You can call me Sam", "Sam"),
        ("Nova, this is Priya speaking", "Priya"),
    ],
)
def test_introductions_give_the_name(text, name):
    intro = find_name(text)
    assert intro is not None and intro.name == name and intro.user_id == user_slug(name)


@pytest.mark.parametrize(
    "text",
    [
        "I'm tired today",
        "I am feeling a little tired today.",
        "i'm maria",  # lower case and not enrolled: could be anything the ASR heard
        "What is your name?",
        "It's a nice day",
        "I'm Nova",  # a robot's name is never the user's
        "",
    ],
)
def test_things_that_are_not_introductions(text):
    assert find_name(text, exclude=("Nova", "Echo")) is None


def test_enrolled_names_match_case_insensitively():
    intro = find_name("i'm maria", enrolled=("Maria", "Alex"))
    assert intro is not None and intro.enrolled and intro.name == "Maria" and intro.user_id == "maria"
    assert find_name("i'm tired", enrolled=("Maria",)) is None


def test_tracker_keeps_the_speaker_until_someone_else_introduces_themselves():
    tracker = IdentityTracker("participant", enrolled=("Alex",), exclude=("Nova",))
    assert tracker.update("Hello there") == ("participant", None)
    user, note = tracker.update("My name is alex.")
    assert user == "alex" and note is not None and "Alex" in note and "enrolled" in note
    assert tracker.update("What can you do?") == ("alex", None)
    assert tracker.update("I'm Alex") == ("alex", None)  # same person again: no new note
    user, note = tracker.update("Hi, I'm Bea.")
    assert user == "bea" and "new user" in (note or "")
    tracker.reset()
    assert tracker.user_id == "participant"


def test_slugs():
    assert user_slug("Jean Luc") == "jean-luc"
    assert user_slug("  ") == "participant"
    assert user_slug("Maria-José") == "maria-josé"


@pytest.mark.parametrize("text, user", [("Hi, I'm Zoë.", "zoë"), ("My name is Łukasz.", "łukasz"),
                                        ("Hi, I'm Søren, nice to meet you", "søren")])
def test_names_in_any_script(text, user):
    assert IdentityTracker("bob").update(text)[0] == user


@pytest.mark.parametrize(
    "text",
    [
        "It's Monday today",
        "I'm Italian",
        "Call me later",
        "It's Orion's turn",
        "Nova, this is Alice on the photo.",
        "I'm here with my son Leo.",
        "Don't call me Shirley.",
        "I'm Alice's mother.",
    ],
)
def test_look_alikes_never_switch_the_user(text):
    """Issue 25, D10: ordinary sentences made users called monday, italian, later and orion-s."""
    tracker = IdentityTracker("bob", enrolled=("Alice",), exclude=("Nova", "Orion"))
    assert tracker.update(text)[0] == "bob"
    assert tracker.user_id == "bob" and tracker.name is None


def test_a_weak_introduction_waits_for_confirmation():
    tracker = IdentityTracker("bob", enrolled=("Alice",), exclude=("Nova", "Orion"))
    user, note = tracker.update("Nova, this is Alice on the photo.")
    assert user == "bob" and tracker.pending is not None and tracker.pending.name == "Alice"
    assert note is not None and "not clear" in note
    assert tracker.update("Yes.")[0] == "bob"  # a bare yes does not say whose name it was
    user, note = tracker.update("Yes, Alice.")
    assert user == "alice" and "introduced themselves as Alice" in (note or "")
    assert tracker.pending is None


def test_a_pending_name_expires_unconfirmed():
    tracker = IdentityTracker("bob", exclude=("Nova",))
    tracker.update("Orion, this is Kim in the video.")
    assert tracker.pending is not None
    tracker.update("She is my cousin.")
    tracker.update("We went hiking.")
    assert tracker.pending is None
    assert tracker.update("Yes, Kim.")[0] == "bob"


def test_a_clear_introduction_still_switches_at_once():
    tracker = IdentityTracker("bob", exclude=("Nova",))
    assert tracker.update("Hello, the name's Bond.")[0] == "bond"
    assert tracker.update("Good afternoon. My name is Professor Okafor.")[0] == "okafor"
    assert tracker.update("My name is Mary Ann.")[0] == "mary-ann"
