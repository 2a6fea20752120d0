"""The reply checker against robot lines I labelled by hand from real runs (the 0.5B and the 1.5B model, the
project's demo and scenarios written for this, see docs/BENCHMARKS.md, Replies). The thresholds are what the
checker reaches there; a check whose precision drops misleads researchers, so precision is held highest."""

from __future__ import annotations

from pathlib import Path

import pytest

from m2hri_edge.study.dialogue import load_dialogue
from m2hri_edge.study.replies import check_dialogues, load_labels, score

DATA = Path(__file__).parent / "data" / "replies"
# check -> (lowest precision, lowest recall, fewest labelled positives), a little under what it reaches
FLOORS = {
    "request_compliance": (0.95, 0.95, 30),
    "user_part": (0.95, 0.8, 12),  # few positives: the 1.5B's request runs
    "perspective": (0.8, 0.9, 25),  # false alarms: the robot's own view of what the user just named
    "answers": (0.95, 0.95, 20),
    "non_sequitur": (0.95, 0.95, 50),
    "persona_leak": (0.95, 0.7, 10),
    "repetition": (0.95, 0.5, 25),
}


@pytest.fixture(scope="module")
def scores() -> dict:
    labels = load_labels(DATA / "labels.jsonl")
    files = sorted({x["file"] for x in labels})
    return {"scores": score(check_dialogues([load_dialogue(DATA / f) for f in files]), labels)}


def test_every_robot_line_of_the_labelled_transcripts_is_labelled() -> None:
    labels = load_labels(DATA / "labels.jsonl")
    labelled = {(x["file"], x["turn"], x["agent"]) for x in labels}
    lines = {line.key for f in {x["file"] for x in labels} for line in load_dialogue(DATA / f).lines}
    assert lines == labelled and len(labelled) == len(labels) >= 200


@pytest.mark.parametrize("check", sorted(FLOORS))
def test_each_check_reaches_its_precision_and_recall(scores: dict, check: str) -> None:
    s = scores["scores"][check]
    precision, recall, positives = FLOORS[check]
    assert s["labelled_positive"] >= positives
    assert s["precision"] >= precision, f"false alarms: {s['false_alarms']}"
    assert s["recall"] >= recall, f"missed: {s['missed']}"
