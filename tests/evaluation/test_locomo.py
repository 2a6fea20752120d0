"""The LoCoMo audit is matched by conversation and question, on small synthetic files (no eval data)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest

from m2hri_edge.cli import main
from m2hri_edge.evaluation.locomo import load_locomo

from .eval_runs import locomo_conversation


def _conversation(sample_id: str, questions: list[str]) -> dict[str, Any]:
    qa = [{"question": q, "answer": "x", "evidence": ["D1:1"], "category": 4} for q in questions]
    return locomo_conversation(sample_id, qa)


def _entry(question_id: str, question: str, evidence: list[str]) -> dict[str, Any]:
    return {"question_id": question_id, "question": question, "error_type": "WRONG_CITATION",
            "cited_evidence": ["D1:1"], "correct_evidence": evidence}


@pytest.fixture
def split(tmp_path: Path) -> Path:
    """A split holding LoCoMo's 5th and 6th conversations (conv-43, conv-44), not its first ones."""
    data = [
        _conversation("conv-43", ["What is Ann's cat called?", "What did Ben start?"]),
        _conversation("conv-44", ["Where does Miso sleep?", "What did Ben start?", "What did Ben start?"]),
    ]
    (tmp_path / "locomo_dev.json").write_text(json.dumps(data), encoding="utf-8")
    return tmp_path


def _write_audit(folder: Path, entries: list[dict[str, Any]]) -> Path:
    path = folder / "locomo_audit_dev.json"
    path.write_text(json.dumps(entries), encoding="utf-8")
    return path


def _evidence(convs: list[Any]) -> dict[str, tuple[str, ...]]:
    return {q.qid: q.evidence for c in convs for q in c.questions}


def test_corrections_land_on_the_question_they_were_written_for(split: Path) -> None:
    # the audit numbers conv-44 as LoCoMo's conversation 5, though it is the 2nd in this file
    audit = _write_audit(split, [
        _entry("locomo_5_qa0", "Where does Miso sleep?", ["D1:3"]),
        _entry("locomo_4_qa1", "What did Ben start?", ["D1:2"]),
    ])
    plain = _evidence(load_locomo(split / "locomo_dev.json"))
    fixed = _evidence(load_locomo(split / "locomo_dev.json", audited=audit))
    assert fixed["locomo_5_qa0"] == ("D1:3",) and fixed["locomo_4_qa1"] == ("D1:2",)
    changed = {qid for qid in plain if plain[qid] != fixed[qid]}
    assert changed == {"locomo_5_qa0", "locomo_4_qa1"}


def test_a_repeated_question_is_matched_at_the_audits_position(split: Path) -> None:
    audit = _write_audit(split, [_entry("locomo_5_qa2", "What did Ben start?", ["D1:2"])])
    fixed = _evidence(load_locomo(split / "locomo_dev.json", audited=audit))
    assert fixed["locomo_5_qa2"] == ("D1:2",) and fixed["locomo_5_qa1"] == ("D1:1",)


def test_an_entry_whose_position_moved_is_found_by_its_question(split: Path) -> None:
    audit = _write_audit(split, [_entry("locomo_4_qa7", "what is ann's  cat called?", ["D1:3"])])
    fixed = _evidence(load_locomo(split / "locomo_dev.json", audited=audit))
    assert fixed["locomo_4_qa0"] == ("D1:3",)


@pytest.mark.parametrize(
    ("entry", "message"),
    [
        # conv-26 is LoCoMo's first conversation; this split does not hold it
        (_entry("locomo_0_qa0", "What is Ann's cat called?", ["D1:3"]), "conv-26, which is not in"),
        (_entry("locomo_4_qa0", "Which city does Ann live in?", ["D1:3"]), "no question of conv-43"),
        (_entry("locomo_12_qa0", "What is Ann's cat called?", ["D1:3"]), "no locomo_12"),
        (_entry("conv-43-qa0", "What is Ann's cat called?", ["D1:3"]), "is not locomo_<conversation>_qa<n>"),
        (_entry("locomo_4_qa0", "What is Ann's cat called?", ["session one"]), "correct_evidence"),
        (_entry("locomo_5_qa0", "What did Ben start?", ["D1:2"]), "at questions [1, 2], none at 0"),
    ],
)
def test_an_entry_that_matches_nothing_is_refused_by_the_cli(
    split: Path, entry: dict[str, Any], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    _write_audit(split, [_entry("locomo_5_qa0", "Where does Miso sleep?", ["D1:3"]), entry])
    assert main(["eval", "memory", "--data", str(split), "--audited"]) == 2
    err = capsys.readouterr().err
    assert message in err and "entry 1" in err and "locomo_audit_dev.json" in err
    assert "Traceback" not in err
