"""Recalled memories as the robot would say them to the user (planner.memory_person = "second")."""

from __future__ import annotations

import pytest

from m2hri_edge.memory.records import MemoryHit, fact_to_user, render_hits, second_person

FACT = MemoryHit("The user's dog is called Pepper", "semantic", 0.9, {"user_id": "marta"})
EPISODE = MemoryHit('marta said: "I grew up in Lisbon." Nova replied: "How lovely!"', "episodic", 0.8,
                    {"user_id": "marta", "created_at": 86400})
SHARED = MemoryHit("The robots meet at noon", "semantic", 0.7, {"user_id": "__shared__"})


@pytest.mark.parametrize(("fact", "said"), [
    ("The user's sister lives in Lyon", "your sister lives in Lyon."),
    ("The user really likes jazz", "you really like jazz."),
    ("The user is allergic to peanuts", "you are allergic to peanuts."),
    ("The user has a cat named Mochi", "you have a cat named Mochi."),
    ("The user studies Welsh", "you study Welsh."),
    ("The user watches hockey", "you watch hockey."),
    ("The user was born in Osaka", "you were born in Osaka."),
    ("The user supports Celtic", "you support Celtic."),
    ("The user rarely eats meat", "you rarely eat meat."),
])
def test_facts_about_the_user_are_said_to_them(fact, said):
    assert fact_to_user(fact) == said


def test_statements_naming_the_user_are_said_to_them():
    assert fact_to_user("Ruth's favourite colour is teal", "Ruth") == "your favourite colour is teal."
    assert fact_to_user('Ruth said: "Ruth really loves teal"', "Ruth") == "you told me: you really love teal."


def test_the_users_own_words_are_turned_to_them():
    assert second_person("I'm Sam and my sister lives in Lyon, I visit her.") == \
        "you're Sam and your sister lives in Lyon, you visit her."
    assert second_person("Am I late? I was busy.") == "are you late? you were busy."


def test_second_person_rendering_quotes_the_facts_and_reports_the_users_words():
    lines = render_hits([EPISODE, FACT, SHARED], person="second").splitlines()
    assert lines[0] == '- (fact) "Your dog is called Pepper."'
    assert lines[1] == '- (fact) The robots meet at noon'  # not about the user: as stored
    assert lines[2].startswith('- (episode 1970-01-02) You told me: you grew up in Lisbon. Nova replied:')
    # nowhere a first person that the robot could take as its own
    assert "I grew up" not in "\n".join(lines) and "Marta" not in "\n".join(lines)


def test_third_person_rendering_names_the_user_as_before():
    text = render_hits([FACT, EPISODE])
    assert "Marta's dog is called Pepper" in text and 'Marta said: "Marta ' in text


def test_an_episode_of_someone_else_is_not_turned():
    other = MemoryHit('leo said: "I love chess."', "episodic", 0.5, {"user_id": "marta", "created_at": 0})
    assert 'Leo said: "Leo loves chess."' in render_hits([other], person="second")


def test_the_robot_addressed_is_not_part_of_what_the_user_told():
    hit = MemoryHit('marta said: "Nova, my cat is called Mochi."', "episodic", 0.8, {"user_id": "marta"})
    assert "You told me: your cat is called Mochi." in render_hits([hit], person="second")
    well = MemoryHit('marta said: "Well, my cat is called Mochi."', "episodic", 0.8, {"user_id": "marta"})
    assert "You told me: Well, your cat is called Mochi." in render_hits([well], person="second")


def test_the_third_person_agrees_across_the_same_adverbs():
    from m2hri_edge.memory.records import third_person

    assert third_person("I now live in Lyon", "Ruth") == "Ruth now lives in Lyon"


def test_a_past_form_without_ed_is_the_same_after_any_subject():
    from m2hri_edge.memory.records import third_person

    assert third_person("I grew up in Lisbon and went to school there.", "Marta") == \
        "Marta grew up in Lisbon and went to school there."
    assert third_person("I read everything by Toni Morrison.", "Marta") == \
        "Marta reads everything by Toni Morrison."
