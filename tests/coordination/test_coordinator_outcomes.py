"""Outcomes beyond answer / silent (wait, unclear, to_group) and the trained addressee model's features."""

from __future__ import annotations

import logging

from m2hri_edge.backends.fakes import HashEmbedder
from m2hri_edge.config import CoordinatorConfig
from m2hri_edge.coordination.coordinator import Candidate, Coordinator
from m2hri_edge.coordination.scoring import ScoreModel, SimilarityCache
from m2hri_edge.types import Observation, Utterance, VisualCues
from m2hri_edge.working_memory import WorkingMemory


def _cands(facing: str | None = "Orion") -> list[Candidate]:
    return [Candidate(n, (), Observation(n, 1, "u", "", VisualCues(user_facing=facing == n)), 0.0)
            for n in ("Nova", "Orion")]


def _decide(text: str, *, bias: float = 3.0, facing_w: float = 3.0, outcomes: bool = True, addressee=None):
    model = ScoreModel({}, bias, {"facing": facing_w, "addressee": 5.0}, 0.5)
    coord = Coordinator(CoordinatorConfig(outcomes=outcomes, wait_ratio=0.5, unclear_margin=0.1), model,
                        SimilarityCache(HashEmbedder()), addressee=addressee)
    return coord.decide(1, text, _cands(), WorkingMemory(4))


def test_a_clear_addressee_answers_and_a_close_runner_up_waits() -> None:
    clear = _decide("what now?", facing_w=3.0)
    assert clear.selected == ("Orion",) and clear.outcome == "answer" and clear.standby == ()
    close = _decide("what now?", facing_w=0.3)  # Nova's score is e^-0.6 = 0.55 of Orion's
    assert close.selected == ("Orion",) and close.outcome == "wait" and close.standby == ("Nova",)
    assert "Nova" in close.outcome_reason and "waits" in close.outcome_reason


def test_a_score_just_below_tau_is_unclear_and_far_below_is_silent() -> None:
    near = _decide("hm", bias=-0.2)  # p = 0.45 against tau 0.5
    assert near.selected == () and near.outcome == "unclear" and near.standby == ("Orion",)
    far = _decide("hm", bias=-2.0)
    assert far.selected == () and far.outcome == "silent" and far.standby == ()


def test_everyone_addressed_is_to_group() -> None:
    d = _decide("What do you both think?")
    assert d.outcome == "to_group" and set(d.selected) == {"Nova", "Orion"}


def test_the_switch_off_keeps_answer_and_silent_only() -> None:
    assert _decide("what now?", facing_w=0.3, outcomes=False).outcome == "answer"
    assert _decide("hm", bias=-0.2, outcomes=False).outcome == "silent"
    assert _decide("What do you both think?", outcomes=False).outcome == "answer"


def test_the_outcome_is_logged_with_its_reason(caplog) -> None:
    with caplog.at_level(logging.INFO, logger="m2hri_edge.coordination.coordinator"):
        _decide("what now?", facing_w=0.3)
    assert any("wait Orion" in r.getMessage() and "tau=0.50" in r.getMessage() for r in caplog.records)


class _FakeAddressee:
    """Scores each agent by how many of its lines mention rain."""

    def __init__(self) -> None:
        self.calls: list[dict] = []

    def scores(self, text, lines):
        self.calls.append({k: list(v) for k, v in lines.items()})
        return {k: 0.1 * sum("rain" in t for t in v) for k, v in lines.items()}


def test_the_addressee_model_reads_each_robots_lines_and_its_margin_decides() -> None:
    fake = _FakeAddressee()
    model = ScoreModel({}, 3.0, {"addressee": 20.0}, 0.5)
    coord = Coordinator(CoordinatorConfig(), model, SimilarityCache(HashEmbedder()), addressee=fake)
    wm = WorkingMemory(6)
    for i, (who, said) in enumerate([("Nova", "rain again"), ("Orion", "sunny"), ("Nova", "more rain")]):
        wm.add(Utterance(who, said, i))
    d = coord.decide(3, "is it wet out?", _cands(None), wm)
    assert fake.calls == [{"Nova": ["rain again", "more rain"], "Orion": ["sunny"]}]
    feats = {s.agent: s.features for s in d.scores}
    assert feats["Nova"]["addressee"] == 0.2 and feats["Nova"]["addressee_margin"] == 0.2
    assert feats["Orion"]["addressee_margin"] == -0.2
    assert d.selected == ("Nova",)


def test_a_closed_coordinator_still_scores_with_the_model_and_prepares_nothing() -> None:
    fake = _FakeAddressee()
    coord = Coordinator(CoordinatorConfig(), ScoreModel({}, 3.0, {"addressee": 20.0}, 0.5),
                        SimilarityCache(HashEmbedder()), addressee=fake)
    coord.close()
    wm = WorkingMemory(6)
    wm.add(Utterance("Nova", "rain again", 0))
    wm.add(Utterance("Orion", "sunny", 1))
    assert coord.heard("more rain") is None
    assert coord.decide(2, "is it wet out?", _cands(None), wm).selected == ("Nova",)
    assert fake.calls == [{"Nova": ["rain again"], "Orion": ["sunny"]}]
