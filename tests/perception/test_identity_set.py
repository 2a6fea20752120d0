"""The identity tracker on the labelled sentences of tests/fixtures/identity (see docs/BENCHMARKS.md)."""

from __future__ import annotations

from pathlib import Path

import pytest

from m2hri_edge.evaluation.identity import evaluate, load_set
from tests.conftest import load_script

SETS = Path(__file__).resolve().parents[1] / "fixtures" / "identity"


@pytest.fixture(scope="module")
def rows():
    rows = load_set(SETS / "sentences.jsonl") + load_set(SETS / "heldout.jsonl")
    assert len(rows) >= 100 and sum(r["name"] is not None for r in rows) >= 60
    return rows


def test_switches_are_almost_never_wrong_and_most_introductions_are_heard(rows):
    figures = evaluate(rows)
    assert figures.precision >= 0.98, figures.wrong
    assert figures.recall >= 0.9, figures.missed


def test_the_issue_lines_are_in_the_set_and_do_not_switch(rows):
    issue = {"It's Monday today.", "I'm Italian.", "Call me later.", "It's Orion's turn.",
             "Nova, this is Alice on the photo."}
    chosen = [r for r in rows if r["text"] in issue]
    assert len(chosen) == len(issue)
    assert evaluate(chosen).switches == 0


def test_the_script_prints_the_figures(capsys, tmp_path):
    script = load_script("identity_figures")
    assert script.main([str(SETS / "sentences.jsonl")]) == 0
    assert "precision" in capsys.readouterr().out
    bad = tmp_path / "bad.jsonl"
    bad.write_text('{"text": 3}\n')
    assert script.main([str(bad)]) == 2
