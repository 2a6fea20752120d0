"""The coordinator: name rules, calibrated scores against
tau, fail-closed, and the no-coordination baseline."""

from __future__ import annotations

import pytest

from m2hri_edge.backends.fakes import HashEmbedder, ReplayChat
from m2hri_edge.config import CoordinatorConfig
from m2hri_edge.coordination.addressing import find_addressing
from m2hri_edge.coordination.coordinator import Candidate, Coordinator, LocalDecider, llm_probe
from m2hri_edge.coordination.scoring import ScoreModel, SimilarityCache
from m2hri_edge.types import Observation, Utterance, VisualCues
from m2hri_edge.working_memory import WorkingMemory
from tests.helpers import REPO

NAMES = {"Nova": ("Nova",), "Orion": ("Orion",)}

ADDRESS_NOVA = [
    "Nova, what do you think?", "Hey Nova, tell me a story.", "What is your favourite food, Nova?",
    "nova can you wave", "Hi Nova!", "Noah, how are you today?", "Nover, show me a dance",
    "Novah do you like cats", "Nowa what time is it", "Nova, does Orion like jazz?",
    "Thanks, Nova!", "Okay Nova, your turn.", "nova tell me about yourself", "Nova please sit down",
]
ADDRESS_ORION = [
    "Orion, what do you think?", "Hey Orion, tell me a joke.", "What do you like, Orion?",
    "orion can you nod", "Orian, are you there?", "O'Ryan, what's up?", "Oreon, do you agree?",
    "Orrion tell me something", "Orion, is Nova right?", "Excuse me Orion, one question.",
]


@pytest.mark.parametrize("text", ADDRESS_NOVA)
def test_names_and_misspellings_address_nova(text):
    assert find_addressing(text, NAMES).decided == ("Nova",)


@pytest.mark.parametrize("text", ADDRESS_ORION)
def test_names_and_misspellings_address_orion(text):
    assert find_addressing(text, NAMES).decided == ("Orion",)


@pytest.mark.parametrize("text", ["No, I don't know.", "Now a question.", "I know a novel about origins.",
                                  "Over there, on the area rug.", "What do you think?"])
def test_ordinary_words_are_not_names(text):
    assert find_addressing(text, NAMES).named == {}


@pytest.mark.parametrize(
    "text", ["What do you both think?", "Everyone, listen.", "Hello you two!", "Thanks everybody"]
)
def test_plural_address(text):
    assert find_addressing(text, NAMES).everyone


def model(**kw):
    return ScoreModel.load(REPO / "configs" / "coordinator_weights.toml") if not kw else ScoreModel(**kw)


def candidates(facing=None):
    return [
        Candidate("Nova", (), Observation("Nova", 1, "u", "", VisualCues(user_facing=facing == "Nova")), 1.0),
        Candidate(
            "Orion", (), Observation("Orion", 1, "u", "", VisualCues(user_facing=facing == "Orion")), -1.0
        ),
    ]


def coordinator(chat=None, m=None, **cfg):
    return Coordinator(CoordinatorConfig(**cfg), m or model(), SimilarityCache(HashEmbedder()), chat)


def test_named_robot_answers_without_calling_the_model():
    chat = ReplayChat([])  # any call would raise
    d = coordinator(chat).decide(1, "Orion, do you like rain?", candidates(), WorkingMemory(4))
    assert d.selected == ("Orion",) and d.rule == "name" and chat.calls == []
    assert {s.agent for s in d.scores} == {"Nova", "Orion"} and all(s.reason for s in d.scores)


def test_everyone_addressed_selects_both_within_top_k():
    d = coordinator().decide(1, "What do you both think?", candidates(), WorkingMemory(4))
    assert set(d.selected) == {"Nova", "Orion"} and d.rule == "all"
    d1 = coordinator(top_k=1).decide(1, "What do you both think?", candidates(), WorkingMemory(4))
    assert len(d1.selected) == 1


def test_empty_input_means_nobody():
    d = coordinator().decide(1, "   ", candidates(), WorkingMemory(4))
    assert d.selected == () and d.rule == "empty"


LLM_MODEL = dict(respond={"llm_respond": 4.0, "second_person": 1.0}, respond_bias=0.0,
                 address={"llm_share": 4.0, "sim_margin": 2.0}, tau=0.5)


def test_garbage_from_the_model_fails_closed_to_nobody():
    chat = ReplayChat(["%%%garbage"])
    d = coordinator(chat, model(**LLM_MODEL)).decide(
        1, "what should I cook tonight?", candidates(), WorkingMemory(4)
    )
    assert d.selected == () and d.rule == "fail_closed" and "no option letter" in d.error


def test_fail_closed_keeps_a_named_robot():
    chat = ReplayChat(["!!"])
    d = coordinator(chat, model(**LLM_MODEL)).decide(
        1, "I agree with Orion and Nova on that", candidates(), WorkingMemory(4)
    )
    assert d.rule == "fail_closed" and set(d.selected) == {"Orion", "Nova"}


def test_model_probability_drives_the_choice():
    # letters: A) Nova B) Orion C) both D) nobody
    chat = ReplayChat(["B"], logprobs={"B": -0.1, "A": -3.0, "D": -4.0})
    d = coordinator(chat, model(**LLM_MODEL)).decide(
        1, "what do you think about rain?", candidates(), WorkingMemory(4)
    )
    assert d.rule == "model" and d.selected == ("Orion",)
    scores = {s.agent: s.score for s in d.scores}
    assert 0 <= scores["Nova"] < d.tau <= scores["Orion"] <= 1


def test_model_saying_nobody_selects_nobody():
    chat = ReplayChat(["D"], logprobs={"D": -0.05, "A": -4.0})
    d = coordinator(chat, model(**LLM_MODEL)).decide(1, "hmm, let me think", candidates(), WorkingMemory(4))
    assert d.selected == () and d.rule == "model"


def test_llm_probe_reads_letters_not_typed_numbers():
    chat = ReplayChat(["0.5"])
    with pytest.raises(Exception, match="no option letter"):
        llm_probe(chat, "hi", ["Nova", "Orion"], [])


def test_similarity_to_a_robots_lines_picks_it():
    wm = WorkingMemory(4)
    wm.add(Utterance("User", "tell me about space", 1))
    wm.add(Utterance("Nova", "Rockets and galaxies and black holes are amazing", 1))
    wm.add(Utterance("Orion", "I prefer gardening and tomatoes", 1))
    d = coordinator().decide(2, "why do you like tomatoes and gardening?", candidates(), wm)
    top = max(d.scores, key=lambda s: s.score)
    assert top.agent == "Orion"


def test_facing_cue_raises_that_robots_score():
    plain = {
        s.agent: s.score for s in coordinator().decide(1, "what now?", candidates(), WorkingMemory(4)).scores
    }
    faced = {
        s.agent: s.score
        for s in coordinator().decide(1, "what now?", candidates("Orion"), WorkingMemory(4)).scores
    }
    assert faced["Orion"] / faced["Nova"] > plain["Orion"] / plain["Nova"]


def test_weights_file_errors_name_the_file(tmp_path):
    bad = tmp_path / "w.toml"
    bad.write_text("[model]\ntau = 2\nrespond_bias = 0\n[model.respond]\n[model.address]\n")
    with pytest.raises(ValueError, match="w.toml: not a coordinator weights file: tau must be in 0..1"):
        ScoreModel.load(bad)
    bad.write_text("[model]\ntau = 0.5\nrespond_bias = 0\n[model.respond]\nluck = 1\n[model.address]\n")
    with pytest.raises(ValueError, match="unknown feature 'luck'"):
        ScoreModel.load(bad)


def test_shipped_weights_round_trip(tmp_path):
    m = model()
    m.save(tmp_path / "w.toml")
    again = ScoreModel.load(tmp_path / "w.toml")
    assert again.tau == pytest.approx(m.tau, abs=1e-4)
    assert again.address["sim_margin"] == pytest.approx(m.address["sim_margin"], abs=1e-5)


def test_local_decider_lets_each_agent_decide_alone():
    chat = ReplayChat(["A", "A"], logprobs={"A": -0.1, "B": -2.5})
    d = LocalDecider(chat, CoordinatorConfig()).decide(
        1, "what is the weather like?", candidates(), WorkingMemory(4)
    )
    assert d.rule == "local" and d.selected == ("Nova", "Orion")  # nobody arbitrates: both talk
    d = LocalDecider(ReplayChat([], default="B", logprobs={"B": -0.1, "A": -3}), CoordinatorConfig()).decide(
        1, "Nova, hi", candidates(), WorkingMemory(4))
    assert d.selected == ("Nova",)


@pytest.mark.parametrize("text, decided", [
    ("Hi, I'm Noah.", None), ("I am Noah, nice to meet you.", None), ("My name is Noah.", None),
    ("Call me Noah, Orion.", ("Orion",)), ("Noah, can you wave?", ("Nova",)),
])
def test_a_name_the_user_gives_themself_is_not_an_address(text, decided):
    # "Noah" is close enough to "Nova" to be her name misheard, unless the user introduces themself with it
    assert find_addressing(text, NAMES).decided == decided


def test_the_respond_prior_follows_the_settings_share_of_turns_for_the_robots(tmp_path):
    import math

    model = ScoreModel.load(REPO / "configs" / "coordinator_weights.toml")
    assert 0 < model.addressed_share < 1
    one_user = model.with_addressed_share(0.95)
    features = {"question": 0.0, "max_sim": 0.1}
    logit = lambda p: math.log(p / (1 - p))  # noqa: E731
    shift = logit(one_user.p_respond(features)) - logit(model.p_respond(features))
    assert shift == pytest.approx(logit(0.95) - logit(model.addressed_share))
    # the same share as the fitting data changes nothing
    assert model.with_addressed_share(model.addressed_share).p_respond(features) == pytest.approx(
        model.p_respond(features))
    with pytest.raises(ValueError, match="strictly between 0 and 1"):
        model.with_addressed_share(1.0)
    bare = ScoreModel({}, 0.0, {}, 0.5)
    with pytest.raises(ValueError, match="records no addressed_share"):
        bare.with_addressed_share(0.9)
    # written and read back
    model.save(tmp_path / "w.toml")
    assert ScoreModel.load(tmp_path / "w.toml").addressed_share == pytest.approx(
        model.addressed_share, abs=1e-4
    )


def test_a_one_user_setting_answers_a_plain_statement_the_hospital_prior_leaves_unanswered():
    model = ScoreModel.load(REPO / "configs" / "coordinator_weights.toml")
    coordinator = lambda share: Coordinator(CoordinatorConfig(addressed_share=share), model,  # noqa: E731
                                            SimilarityCache(HashEmbedder()))
    cands = [
        Candidate(n, (), Observation(n, 1, "sam", "I love pizza.", VisualCues(), "text"), 0.0) for n in NAMES
    ]
    assert coordinator(0.0).decide(1, "I love pizza.", cands, WorkingMemory(8)).selected == ()
    assert coordinator(0.95).decide(1, "I love pizza.", cands, WorkingMemory(8)).selected != ()
