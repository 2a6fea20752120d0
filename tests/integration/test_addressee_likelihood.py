"""scripts/addressee_likelihood.py on a real model: reply log-probabilities and the whole measurement."""

from __future__ import annotations

import json
import math

import pytest

from tests.conftest import load_script
from tests.integration.conftest import PLUMBING, _resolve

FORMATS = ("last", "last2", "maxline", "context")


@pytest.fixture(scope="module")
def script():
    return load_script("addressee_likelihood")


@pytest.fixture(scope="module")
def scorer(script):
    return script.ReplyScorer(_resolve(PLUMBING), n_ctx=512)


def test_a_kept_prefix_gives_the_same_log_probability_as_a_fresh_context(script, scorer):
    first = scorer.log_prob("alice: does anyone know how to mount a usb stick?\nbob:", "try sudo mount /dev/sdb1 /mnt")
    scorer.log_prob("alice: my wifi keeps dropping\nbob:", "try sudo mount /dev/sdb1 /mnt")  # shares "alice: "
    again = scorer.log_prob("alice: does anyone know how to mount a usb stick?\nbob:", "try sudo mount /dev/sdb1 /mnt")
    fresh = script.ReplyScorer(_resolve(PLUMBING), n_ctx=512).log_prob(
        "alice: does anyone know how to mount a usb stick?\nbob:", "try sudo mount /dev/sdb1 /mnt")
    assert first < 0
    assert again == pytest.approx(first, abs=1e-3)
    assert fresh == pytest.approx(first, abs=1e-3)


def test_the_model_finds_the_fitting_reply_likelier(scorer):
    prompt = "The capital of France is"
    assert scorer.log_prob(prompt, "Paris.") > scorer.log_prob(prompt, "a purple sock drawer.")


def test_an_empty_reply_is_refused(scorer):
    with pytest.raises(ValueError, match="at least one token"):
        scorer.log_prob("alice: hi\nbob:", "")


def test_the_script_reports_every_format_on_a_small_slice(script, tmp_path, capsys):
    rows = []
    for i in range(5):
        rows.append({
            "id": f"t-{i}", "speaker": "carol", "candidates": ["alice", "bob"], "addressee": "alice" if i % 2 else "bob",
            "context": [{"speaker": "alice", "text": f"how do I install package number {i}?"},
                        {"speaker": "bob", "text": "the weather is nice today"}],
            "text": f"run apt install package{i}",
        })
    (tmp_path / "addressee_2way_dev.jsonl").write_text("\n".join(map(json.dumps, rows)), encoding="utf-8")
    out = tmp_path / "scores.json"
    code = script.main(["--data", str(tmp_path), "--limit", "5", "--model", str(_resolve(PLUMBING)),
                        "--formats", *FORMATS, "--embed-backend", "hash", "--json", str(out)])
    printed = capsys.readouterr().out
    assert code == 0
    assert "5 two-way items" in printed
    for name in ("similarity alone", *(f"likelihood, {f}" for f in FORMATS), "similarity + likelihood (maxline)"):
        assert f"| {name}" in printed
    scores = json.loads(out.read_text(encoding="utf-8"))
    assert scores["targets"] == [1, 0, 1, 0, 1]
    for fmt in FORMATS:
        assert len(scores["log_prob"][fmt]) == 5
        assert all(math.isfinite(v) and v < 0 for pair in scores["log_prob"][fmt] for v in pair)


def test_a_limit_below_one_is_refused(script, tmp_path):
    with pytest.raises(SystemExit):
        script.main(["--data", str(tmp_path), "--limit", "0"])
