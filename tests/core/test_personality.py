"""f_trait descriptors, behaviour limits from personality, and the in-character filter."""

from __future__ import annotations

import itertools

import pytest

from m2hri_edge.config import TRAITS, Personality
from m2hri_edge.personality import behaviour_of, character_violations, describe_trait, persona_block, scrub

PAIRS = list(itertools.product(TRAITS, range(1, 6)))


def test_there_are_25_pairs():
    assert len(PAIRS) == 25


@pytest.mark.parametrize(("trait", "level"), PAIRS)
def test_descriptor_for_every_trait_level(trait, level):
    d = describe_trait(trait, level)
    if level == 3:
        assert d is None
        return
    assert d.startswith("extremely " if level in (1, 5) else "somewhat ")
    # the two poles of a trait never share their descriptor
    other = describe_trait(trait, 6 - level)
    assert other != d and other.split(" ", 1)[1] != d.split(" ", 1)[1]
    # deterministic
    assert describe_trait(trait, level) == d


@pytest.mark.parametrize("bad", [0, 6, 2.5, True, "4"])
def test_descriptor_rejects_bad_levels(bad):
    with pytest.raises(ValueError):
        describe_trait("openness", bad)


def test_unknown_trait():
    with pytest.raises(ValueError, match="unknown trait 'humour'"):
        describe_trait("humour", 4)


def p(**kw) -> Personality:
    base = dict.fromkeys(TRAITS, 3)
    base.update(kw)
    return Personality(**base)


def test_extraversion_sets_how_much_the_robot_says_and_moves():
    low, mid, high = behaviour_of(p(extraversion=1)), behaviour_of(p()), behaviour_of(p(extraversion=5))
    assert low.max_words < mid.max_words < high.max_words
    assert low.max_motions <= mid.max_motions <= high.max_motions
    assert low.volunteer < 0 < high.volunteer
    assert low.filler == "" and high.filler


def test_persona_block_shows_behaviour_not_only_adjectives():
    block = persona_block(p(agreeableness=1, neuroticism=5))
    assert "extremely blunt" in block and "extremely anxious" in block
    assert "give no compliments" in block and "worries" in block
    assert "Say at most" in block
    neutral = persona_block(p())
    assert "balanced" in neutral


@pytest.mark.parametrize(
    ("text", "code"),
    [
        ("As an AI language model, I can't have hobbies.", "ai_disclaimer"),
        ("I don't have personal opinions, but painting is nice.", "ai_disclaimer"),
        ("As an extremely reserved robot, I prefer quiet.", "names_trait"),
        ("My extraversion makes me love parties!", "names_trait"),
        ("I'm extremely outgoing, so yes!", "names_trait"),
        ("I'm sorry, but I can't help with that.", "refusal"),
        ("I'm sorry, but I don't have any information about what you like to eat.", "refusal"),
        ("Here are ideas: 1. paint 2. sing", "list"),
        ("- paint\n- sing", "list"),
        ("**Great** idea!", "markup"),
        ("I'm Am\u0430\u0440a.", "garbled"),  # two Cyrillic letters inside a Latin name
        ("Well, I'm just here to help you out.", "assistant"),
        ("I'm here to assist you with any questions you may have!", "assistant"),
        ("Let me know if you need anything else.", "assistant"),
        ("How can I help you today?", "assistant"),
    ],
)
def test_character_violations_found(text, code):
    assert code in character_violations(text)


@pytest.mark.parametrize(
    "text",
    ["Oh no, what if the party runs late? I'd study.", "Painting? Sure. Quiet, simple fun.",
     "That podcast idea has a weak hook, honestly.", "Wow! Let's try pottery on Mars!",
     "I don't know what you like to eat yet. Tell me?", "I'm sorry to hear that, I don't have any pets.",
     "Zo\u00eb loves cr\u00e8me br\u00fbl\u00e9e.", "Tokyo is \u6771\u4eac in Japanese.",
     "I'm glad I could help you move the sofa.", "Can I help you carry that? Sure I can."],
)
def test_in_character_lines_pass(text):
    assert character_violations(text) == []


def test_scrub_keeps_in_character_sentences_within_the_word_limit():
    text = "As an AI, I have no hobbies. I like quiet walks. 1. reading 2. chess. Tea is nice too."
    out = scrub(text, max_words=8)
    assert "AI" not in out and "1." not in out
    assert out.startswith("I like quiet walks.")
    assert len(out.split()) <= 8
    assert scrub("As an AI language model I cannot.", 10) == ""


def test_scrub_says_each_sentence_once():
    assert scrub("I'm glad to meet you. I'm glad to meet you! Tea?", 30) == "I'm glad to meet you. Tea?"


def test_a_long_sentence_is_cut_only_when_nothing_was_said_before_it():
    long = "We could also consider the frequency of the buses and the time of day they run."
    assert (
        scrub(long, 10) == "We could also consider the frequency of the buses."
    )  # alone: better than silence
    assert scrub(long, 10, cut_long=False) == ""  # after a first sentence: dropped, never spoken cut off


@pytest.mark.parametrize(("sentence", "cut"), [
    # seen in the 1.5B study runs: "... based solely." The cut ends at the last clause within the limit
    ("AI grading can be useful, but it should never be the only basis for a grade or be based solely on it.",
     "AI grading can be useful."),
    ("I would stay home and study for the exam because it matters more than one party.",
     "I would stay home and study for the exam."),
    ("Honestly that sounds odd to me.", "Honestly that sounds odd to me."),  # within the limit: unchanged
])
def test_a_cut_sentence_ends_on_a_clause_or_a_word_that_needs_nothing_after_it(sentence, cut):
    assert scrub(sentence, 10) == cut
