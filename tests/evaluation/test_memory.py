"""LoCoMo evaluation pieces: the official token F1, evidence recall, the loader, and short real runs."""

from __future__ import annotations

from pathlib import Path

import pytest

from m2hri_edge.backends.fakes import HashEmbedder
from m2hri_edge.evaluation.locomo import first_sessions, load_locomo
from m2hri_edge.evaluation.memory import (
    answer_f1,
    evaluate,
    evidence_recall,
    format_table,
    scenario_recall,
    token_f1,
)

DATA = Path(__file__).resolve().parents[3] / "shared" / "eval" / "memory"
LOCOMO = DATA / "locomo_dev.json"
SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
needs_data = pytest.mark.skipif(not LOCOMO.is_file(), reason=f"LoCoMo dev data not found at {LOCOMO}")


def test_token_f1_matches_locomo_normalization() -> None:
    assert token_f1("7 May 2023", "7 May 2023") == 1.0
    assert token_f1("The painting!", "painting") == 1.0  # articles and punctuation do not count
    assert token_f1("painted sunrises", "paints a sunrise") == 1.0  # Porter stems
    assert token_f1("May 7", "7 May 2023") == pytest.approx(0.8)
    assert token_f1("", "anything") == 0.0


def test_answer_f1_per_category() -> None:
    assert answer_f1("Not mentioned in the memories", "whatever", 5) == 1.0
    assert answer_f1("In May", "whatever", 5) == 0.0
    # multi-hop: each gold part is matched by its best predicted part
    assert answer_f1("pottery, camping", "camping, pottery", 1) == 1.0
    assert answer_f1("pottery", "camping, pottery", 1) == 0.5
    assert answer_f1("counseling", "counseling; psychology", 3) == 1.0


def test_evidence_recall() -> None:
    assert evidence_recall([("D1:3",), ("D2:1",)], ["D1:3", "D4:4"]) == 0.5
    assert evidence_recall([], ["D1:3"]) == 0.0


@needs_data
def test_loader_reads_every_turn_with_its_dialogue_id() -> None:
    convs = load_locomo(LOCOMO)
    assert len(convs) == 4 and sum(len(c.records) for c in convs) == 2080
    first = convs[0]
    rec = next(r for r in first.records if r.evidence == ("D1:14",))
    assert rec.text.startswith("Melanie: ") and "sunrise" in rec.text
    assert rec.context.startswith("Caroline: "), "the previous turn is indexed with each memory"
    assert all(r.user_id == first.user_id for r in first.records)
    q = next(q for q in first.questions if q.text == "When did Melanie paint a sunrise?")
    assert q.evidence == ("D1:12",)
    audited = load_locomo(LOCOMO, audited=DATA / "locomo_audit_dev.json")
    q2 = next(q for q in audited[0].questions if q.text == "When did Melanie paint a sunrise?")
    assert q2.evidence == ("D1:14",)


@needs_data
def test_quick_run_with_fake_embeddings(tmp_path: Path) -> None:
    convs = load_locomo(LOCOMO)[:1]
    result = evaluate(convs, embedder=HashEmbedder(256), limit=40, data_dir=tmp_path)
    recall = result["evidence_recall"]
    assert result["questions"] == 40 and set(recall) == {
        f"{m}@{k}" for m in ("hybrid", "dense", "lexical") for k in (5, 10)
    }
    assert recall["lexical@10"]["all"] > 0.4, (
        "BM25 over LoCoMo turns should find a good share of the evidence"
    )
    assert recall["hybrid@10"]["all"] >= recall["hybrid@5"]["all"]
    assert "| hybrid@10 |" in format_table(result)


@pytest.mark.model
@needs_data
def test_hybrid_recall_on_one_conversation_with_minilm(real_embedder: object, tmp_path: Path) -> None:
    conv = first_sessions(load_locomo(LOCOMO)[0], 6)
    assert 100 < len(conv.records) < 200 and len(conv.questions) >= 40
    result = evaluate([conv], embedder=real_embedder, data_dir=tmp_path)
    r = {k: v["all"] for k, v in result["evidence_recall"].items()}
    # the full dev run gives about 0.74 hybrid@10 (docs/BENCHMARKS.md); a smaller memory is easier
    assert r["hybrid@10"] >= 0.55, r
    assert r["hybrid@10"] >= r["dense@10"], r


def test_preference_scenario_memory_on_and_off() -> None:
    emb = HashEmbedder(256)
    on = scenario_recall(SCENARIOS / "memory_preferences.yaml", embedder=emb, limit=5)
    off = scenario_recall(SCENARIOS / "memory_preferences_off.yaml", embedder=emb, limit=5)
    assert on["users"] == 5 and on["expected"] == 20
    assert on["recall_rate"] >= 0.95, on["misses"]
    assert off["recall_rate"] == 0.0 and off["long_term"] is False


@needs_data
def test_answer_run_writes_as_it_goes_and_resumes(tmp_path: Path) -> None:
    from m2hri_edge.backends.fakes import ReplayChat

    conv = first_sessions(load_locomo(LOCOMO)[0], 3)
    results = tmp_path / "answers.jsonl"
    chat = ReplayChat(default="not mentioned")

    def run(n: int) -> dict[str, object]:
        return evaluate(
            [conv],
            embedder=HashEmbedder(64),
            limit=4,
            chat=chat,
            answer_limit=n,
            data_dir=tmp_path,
            answer_modes=("hybrid", "lexical"),
            answers_path=results,
        )

    first = run(2)
    assert len(chat.calls) == 4 and len(results.read_text().splitlines()) == 4, (
        "2 questions x 2 modes, each on disk"
    )
    # an interruption cuts the last line in half: that one answer is asked again, the others are reused
    lines = results.read_text().splitlines()
    results.write_text("\n".join(lines[:-1]) + "\n" + lines[-1][: len(lines[-1]) // 2])
    second = run(3)
    assert len(chat.calls) == 4 + 1 + 2, (
        "only the cut answer and the new question's two modes reach the model"
    )
    assert second["answered"]["all"] == 3 and set(second["answer_f1"]) == {"hybrid", "lexical"}
    assert first["answer_s"]["new"] == 4 and second["answer_s"]["new"] == 3
    assert "| answer F1 (lexical) |" in format_table(second)
    third = run(3)
    assert len(chat.calls) == 7 and third["answered"]["all"] == 3, "a complete run resumes to nothing to do"
    budget = evaluate(
        [conv],
        embedder=HashEmbedder(64),
        limit=4,
        chat=chat,
        answer_limit=4,
        data_dir=tmp_path,
        answer_modes=("hybrid", "lexical"),
        answers_path=results,
        answer_budget_s=0.0,
    )
    assert len(chat.calls) == 7 and budget["answer_s"]["left_for_a_resumed_run"] == 2, (
        "no time left: none asked"
    )


def test_answered_questions_are_spread_over_the_list() -> None:
    from m2hri_edge.evaluation.memory import _spread

    assert _spread(10, 3) == {0, 3, 6} and _spread(5, None) == set(range(5)) and _spread(3, 8) == {0, 1, 2}
