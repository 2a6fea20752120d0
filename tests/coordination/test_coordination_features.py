"""Coordination features and the selection rule.

Each feature test builds a small conversation where the cue is present and one where it is not,
so a feature that stops firing (or fires everywhere) fails.
"""

from __future__ import annotations

import numpy as np
import pytest

from m2hri_edge.backends.fakes import HashEmbedder
from m2hri_edge.config import CoordinatorConfig
from m2hri_edge.coordination.addressing import find_addressing
from m2hri_edge.coordination.coordinator import Candidate, Coordinator
from m2hri_edge.coordination.scoring import (
    ADDRESS_FEATURES,
    RESPOND_FEATURES,
    ScoreModel,
    SimilarityCache,
    turn_features,
)
from m2hri_edge.types import Observation, Utterance
from m2hri_edge.working_memory import WorkingMemory
from tests.helpers import REPO

ROBOTS = ("Nova", "Orion")


def features(text, lines, *, speaker="User", robots=ROBOTS):
    wm = WorkingMemory(len(lines) + 1)
    for i, (who, said) in enumerate(lines):
        wm.add(Utterance(who, said, i))
    cands = [Candidate(r, (), Observation(r, 1, speaker, text), 0.0) for r in robots]
    coord = Coordinator(CoordinatorConfig(), ScoreModel.load(REPO / "configs" / "coordinator_weights.toml"),
                        SimilarityCache(HashEmbedder()))
    addressing = find_addressing(text, {r: (r,) for r in robots})
    return coord.features(text, cands, wm, addressing)


def test_every_feature_is_computed_for_turn_and_agent():
    turn, per = features("what do you think?", [("User", "hi"), ("Nova", "hello")])
    assert set(turn) == set(RESPOND_FEATURES)
    assert all(set(f) == set(ADDRESS_FEATURES) for f in per.values())


def test_recency_and_spoke_since_user_follow_who_answered_the_user():
    lines = [("Orion", "I like rain"), ("User", "tell me more"), ("Nova", "rain is wet"), ("Carol", "hm")]
    _, per = features("why?", lines)
    assert per["Nova"]["recency"] == pytest.approx(1 / 2) and per["Orion"]["recency"] == pytest.approx(1 / 4)
    assert per["Nova"]["spoke_since_user"] == 1.0 and per["Orion"]["spoke_since_user"] == 0.0


def test_asked_question_is_the_agents_last_line():
    _, per = features("yes", [("Nova", "Do you like jazz?"), ("Orion", "Jazz is fine."), ("Nova", "Great.")])
    assert per["Nova"]["asked_question"] == 0.0  # its last line is not a question any more
    _, per = features("yes", [("Orion", "Jazz is fine."), ("Nova", "Do you like jazz?")])
    assert per["Nova"]["asked_question"] == 1.0 and per["Orion"]["asked_question"] == 0.0


def test_name_mentions_between_speaker_and_agent():
    lines = [("alex", "Orion, what about you"), ("Nova", "alex, I think so"), ("Orion", "maybe")]
    _, per = features("ok", lines, speaker="alex")
    assert per["Nova"]["mentions_user"] == 1.0 and per["Orion"]["mentions_user"] == 0.0
    assert per["Orion"]["user_mentioned"] == 1.0 and per["Nova"]["user_mentioned"] == 0.0


def test_overlap_and_last_line_similarity_pick_the_agent_whose_words_come_back():
    lines = [("Nova", "tomatoes need sun and water"), ("Orion", "black holes bend light")]
    _, per = features("how much water do tomatoes need?", lines)
    assert per["Nova"]["overlap"] > 0.5 and per["Orion"]["overlap"] == 0.0
    assert per["Nova"]["sim_last"] > per["Orion"]["sim_last"]


def test_the_sessions_user_lines_are_the_speakers_whatever_their_id():
    from m2hri_edge.coordination.coordinator import SESSION_USER
    from m2hri_edge.session import USER

    assert SESSION_USER == USER
    # the session stores the user's lines as "User" while perception may call them "alex"
    turn, per = features("and you?", [(USER, "hi"), ("Nova", "hello there"), (USER, "hm")], speaker="alex")
    assert turn["other_human_last"] == 0.0 and turn["same_speaker_last"] == 1.0
    assert per["Nova"]["spoke_since_user"] == 0.0


def test_turn_between_two_people():
    lines = [("ARI", "How can I help?"), ("Pat", "Do you want to eat?")]
    turn, _ = features("Oh yes, me too.", lines, speaker="Com", robots=("ARI",))
    assert (
        turn["other_human_last"] == 1.0 and turn["answers_human"] == 1.0 and turn["robot_spoke_last"] == 0.0
    )
    turn, _ = features(
        "Where is the toilet?", [("Pat", "hm"), ("ARI", "Hello")], speaker="Com", robots=("ARI",)
    )
    assert (
        turn["other_human_last"] == 0.0 and turn["answers_human"] == 0.0 and turn["robot_spoke_last"] == 1.0
    )
    turn, _ = features("Where?", [("Com", "I am hungry")], speaker="Com", robots=("ARI",))
    assert turn["same_speaker_last"] == 1.0


def test_a_robot_talked_about_is_not_talked_to():
    turn, _ = features("Does Nova know where it is?", [])
    assert turn["robot_mentioned"] == 1.0
    turn, _ = features("Nova, where is it?", [])
    assert turn["robot_mentioned"] == 0.0


@pytest.mark.parametrize(("text", "cue"), [
    ("Can it help us?", "third_person_robot"), ("Ask the robot.", "third_person_robot"),
    ("Ok, thanks.", "acknowledgement"), ("Let's go to the cafeteria.", "joint_proposal"),
    ("I think it's at ten.", "hedge"), ("Could you tell me the time?", "request"),
    ("Where is the lift?", "info_question"), ("The appointment is at four, right?", "tag_question"),
])
def test_lexical_cues_fire_on_their_form_only(text, cue):
    assert turn_features(text)[cue] == 1.0
    assert turn_features("The weather was lovely yesterday afternoon.")[cue] == 0.0


def test_exact_name_beats_a_merely_similar_word():
    a = find_addressing("Orion: Noah's ark is a long story", {"Nova": ("Nova",), "Orion": ("Orion",)})
    assert a.decided == ("Orion",) and "Nova" not in a.named
    assert find_addressing("Noah, how are you?", {"Nova": ("Nova",), "Orion": ("Orion",)}).decided == (
        "Nova",
    )
    assert find_addressing(
        "Orian, do you agree with Nova?", {"Nova": ("Nova",), "Orion": ("Orion",)}
    ).decided == ("Orion",)


def test_everyone_after_a_vocative_is_not_plural_address():
    names = {"Nova": ("Nova",), "Orion": ("Orion",)}
    a = find_addressing("Nova, everyone can learn to dance", names)
    assert not a.everyone and a.decided == ("Nova",)
    assert find_addressing("Nova, what do you both think?", names).everyone


def test_second_robot_only_within_pair_ratio():
    m = ScoreModel({}, 0.0, {}, tau=0.5, pair_ratio=0.9)
    assert m.select({"Nova": 0.9, "Orion": 0.85}, cap=2) == ["Nova", "Orion"]
    assert m.select({"Nova": 0.9, "Orion": 0.7}, cap=2) == ["Nova"]
    assert m.select({"Nova": 0.4, "Orion": 0.3}, cap=2) == []
    assert ScoreModel({}, 0.0, {}, tau=0.5).select({"Nova": 0.9, "Orion": 0.89}, cap=2) == ["Nova"]


def test_pair_ratio_round_trips_and_is_checked(tmp_path):
    path = tmp_path / "w.toml"
    ScoreModel({"question": 1.0}, 0.0, {"sim": 1.0}, 0.6, {"turns": np.int64(3), "x": np.float64(0.5)},
               pair_ratio=0.8).save(path)
    assert ScoreModel.load(path).pair_ratio == pytest.approx(0.8)
    path.write_text(path.read_text().replace("pair_ratio = 0.8000", "pair_ratio = 1.5"))
    with pytest.raises(ValueError, match="pair_ratio must be in 0..1"):
        ScoreModel.load(path)


class _CountingEmbedder(HashEmbedder):
    def __init__(self) -> None:
        super().__init__()
        self.batches: list[list[str]] = []

    def embed(self, texts):
        self.batches.append(list(texts))
        return super().embed(texts)


def _cands() -> list[Candidate]:
    return [Candidate(r, (), Observation(r, 1, "user", ""), 0.0) for r in ROBOTS]


def _said(*lines: tuple[str, str]) -> WorkingMemory:
    wm = WorkingMemory(8)
    for i, (who, text) in enumerate(lines):
        wm.add(Utterance(who, text, i))
    return wm


def test_decide_embeds_what_it_lacks_in_one_batch_and_heard_lines_ahead() -> None:
    emb = _CountingEmbedder()
    coord = Coordinator(CoordinatorConfig(), ScoreModel.load(REPO / "configs" / "coordinator_weights.toml"),
                        SimilarityCache(emb))
    wm = _said(("user", "hello there"), ("Nova", "I like rain."), ("Orion", "I like snow."), ("user", "why?"),
               ("Nova", "It smells nice."))
    coord.decide(1, "and you?", _cands(), wm)
    assert len(emb.batches) == 1 and "and you?" in emb.batches[0]  # every line of both robots at once
    future = coord.heard("Snow is quiet.")
    assert future is not None and future.result(timeout=10) is None
    wm.add(Utterance("Orion", "Snow is quiet.", 6))
    emb.batches.clear()
    coord.decide(2, "which is better?", _cands(), wm)
    assert emb.batches == [["which is better?"]]  # the robot's line was embedded while it was said
    assert coord.heard("  ") is None
    coord.close()


def test_the_cache_serves_a_batch_larger_than_it_holds_and_threads_at_once() -> None:
    import threading

    cache = SimilarityCache(HashEmbedder(), capacity=3)
    texts = [f"line {i} words" for i in range(7)]
    want = HashEmbedder().embed(texts)
    assert np.allclose(cache.vectors(texts), want)  # texts evicted by their own batch still come back
    errors: list[BaseException] = []

    def hammer(offset: int) -> None:
        try:
            for i in range(200):
                t = [f"t{(i + offset + k) % 11}" for k in range(4)]
                assert np.allclose(cache.vectors(t), HashEmbedder().embed(t))
        except BaseException as exc:  # noqa: BLE001 - reported below
            errors.append(exc)

    threads = [threading.Thread(target=hammer, args=(k,)) for k in range(3)]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    assert errors == []
