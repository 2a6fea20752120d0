"""LoCoMo's files: conversations, questions and the audit's corrected evidence, as memory records.

Every LoCoMo dialogue turn becomes one episodic memory of the conversation's user scope
(``<sample_id>:<speaker_a>``). The memory text is ``"<speaker>: <text>"`` (plus
``[shares a photo of <caption>]`` when the turn shared an image, as LoCoMo's own baselines do); the
previous turn is kept with it as hidden context, so a reply like "Yes, last Saturday!" can be found by
what it answers. Each memory cites exactly its own dialogue id, so recall is measured per turn.
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from m2hri_edge.datafiles import DataFileError, read_json
from m2hri_edge.memory.records import MemoryRecord

CATEGORIES = {1: "multi_hop", 2: "temporal", 3: "open_domain", 4: "single_hop", 5: "adversarial"}
_EVIDENCE = re.compile(r"D\d+:\d+")
LOCOMO_FILE, AUDIT_FILE = "locomo_dev.json", "locomo_audit_dev.json"
_AUDIT_ID = re.compile(r"locomo_(\d+)_qa(\d+)")
# sample ids of the full LoCoMo (locomo10.json) in its order: the audit's locomo_<n> is the n-th of these
LOCOMO10 = (
    "conv-26",
    "conv-30",
    "conv-41",
    "conv-42",
    "conv-43",
    "conv-44",
    "conv-47",
    "conv-48",
    "conv-49",
    "conv-50",
)


@dataclass(frozen=True)
class Question:
    """One LoCoMo question about one conversation."""

    qid: str
    user_id: str
    text: str
    answer: str
    evidence: tuple[str, ...]
    category: int


@dataclass(frozen=True)
class Conversation:
    """One LoCoMo conversation as memories and questions."""

    sample_id: str
    user_id: str
    records: tuple[MemoryRecord, ...]
    questions: tuple[Question, ...]


def _session_time(text: str) -> float:
    """LoCoMo's "1:56 pm on 8 May, 2023" as unix time (UTC)."""
    for fmt in ("%I:%M %p on %d %B, %Y", "%I:%M %p on %d %b, %Y"):
        try:
            return datetime.strptime(text.strip(), fmt).replace(tzinfo=UTC).timestamp()
        except ValueError:
            continue
    raise ValueError(f"unrecognized LoCoMo session time {text!r}")


def question_id(sample_id: str, qi: int) -> str:
    """The id LoCoMo's audit uses, whatever the split.

    ``locomo_<conversation in the full LoCoMo>_qa<question>``.
    """
    if sample_id in LOCOMO10:
        return f"locomo_{LOCOMO10.index(sample_id)}_qa{qi}"
    return f"{sample_id}_qa{qi}"


def _same_question(a: str, b: str) -> bool:
    return " ".join(a.split()).casefold() == " ".join(b.split()).casefold()


def _audit_target(item: Any, where: str, data: list[dict[str, Any]], path: Path) -> tuple[int, int]:
    """(conversation, question) positions in ``data`` of one audit entry; ValueError if it matches nothing."""
    if not isinstance(item, dict) or not isinstance(item.get("question"), str):
        raise ValueError(f"{where}: expected an object with a question_id and a question")
    m = _AUDIT_ID.fullmatch(str(item.get("question_id", "")))
    if m is None:
        raise ValueError(
            f"{where}: question_id {item.get('question_id')!r} is not locomo_<conversation>_qa<n>"
        )
    conv_n, hint = int(m.group(1)), int(m.group(2))
    if conv_n >= len(LOCOMO10):
        raise ValueError(f"{where}: LoCoMo has {len(LOCOMO10)} conversations, there is no locomo_{conv_n}")
    sample = LOCOMO10[conv_n]
    positions = [ci for ci, conv in enumerate(data) if conv.get("sample_id") == sample]
    if not positions:
        raise ValueError(
            f"{where}: it corrects conversation {sample}, which is not in {path}; "
            f"use the audit file that goes with this data"
        )
    ci = positions[0]
    matches = [
        qi
        for qi, q in enumerate(data[ci]["qa"])
        if _same_question(str(q.get("question", "")), item["question"])
    ]
    if not matches:
        raise ValueError(f"{where}: no question of {sample} in {path} reads {item['question'][:80]!r}")
    if hint in matches:
        return ci, hint
    if len(matches) > 1:
        raise ValueError(
            f"{where}: {sample} asks {item['question'][:80]!r} at questions {matches}, none at {hint}"
        )
    return ci, matches[0]


def audit_fixes(audited: Path, data: list[dict[str, Any]], path: Path) -> dict[tuple[int, int], list[str]]:
    """Corrected evidence by (conversation, question) position in ``data``.

    The audit numbers questions by their position in the full ten-conversation LoCoMo, so each entry is
    matched by its conversation's sample id and its question's text; an entry that matches nothing in
    ``data`` is an error, never a silent miss or a correction applied to another question.
    """
    items = read_json(audited, "LoCoMo audit", expect=list)
    fixes: dict[tuple[int, int], list[str]] = {}
    for n, item in enumerate(items):
        where = f"{audited}: entry {n}"
        target = _audit_target(item, where, data, path)
        evidence = item.get("correct_evidence") or []
        if not isinstance(evidence, list) or not all(
            isinstance(e, str) and _EVIDENCE.fullmatch(e) for e in evidence
        ):
            raise ValueError(f"{where}: correct_evidence must be a list of dialogue ids like 'D1:3'")
        fixes[target] = list(evidence)
    return fixes


def load_locomo(path: str | Path, *, audited: Path | None = None, context: bool = True) -> list[Conversation]:
    """Reads ``locomo_dev.json``; with ``audited`` uses the corrected evidence of the audit file.

    ``context=False`` indexes each turn alone (the ablation of the previous-turn context).
    """
    path = Path(path)
    data = read_json(path, "LoCoMo", expect=list)
    for ci, conv in enumerate(data):
        _check_conversation(conv, f"{path}: conversation {ci}")
    fixes = audit_fixes(Path(audited), data, path) if audited is not None else {}
    out = []
    for ci, conv in enumerate(data):
        try:
            out.append(_conversation(conv, ci, fixes, context))
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            what = f"lacks {exc}" if isinstance(exc, KeyError) else str(exc)
            raise DataFileError(
                f"{path}: conversation {ci} ({conv['sample_id']}): {what}; "
                "expected LoCoMo's layout (turns with speaker, dia_id, text)"
            ) from None
    return out


def _check_conversation(conv: Any, where: str) -> None:
    """The top of one LoCoMo conversation: sample_id, conversation with speaker_a and session_N, qa."""
    if not isinstance(conv, dict):
        raise DataFileError(f"{where}: expected an object with sample_id, conversation and qa")
    missing = [k for k in ("sample_id", "conversation", "qa") if k not in conv]
    if missing:
        raise DataFileError(f"{where}: lacks {', '.join(map(repr, missing))}; expected a LoCoMo file")
    c = conv["conversation"]
    if not isinstance(c, dict) or "speaker_a" not in c or not any(re.fullmatch(r"session_\d+", k) for k in c):
        raise DataFileError(f"{where}: its conversation needs speaker_a and session_1, session_2, ...")
    if not isinstance(conv["qa"], list):
        raise DataFileError(f"{where}: qa must be a list of questions")


def _conversation(
    conv: dict[str, Any], ci: int, fixes: dict[tuple[int, int], list[str]], context: bool
) -> Conversation:
    """One checked LoCoMo conversation as memory records and questions."""
    c = conv["conversation"]
    user = f"{conv['sample_id']}:{c['speaker_a']}"
    records: list[MemoryRecord] = []
    n_sessions = max(int(m.group(1)) for k in c if (m := re.fullmatch(r"session_(\d+)", k)))
    for s in range(1, n_sessions + 1):
        turns = c.get(f"session_{s}") or []
        when = _session_time(c[f"session_{s}_date_time"])
        previous = ""
        for ti, turn in enumerate(turns):
            text = f"{turn['speaker']}: {turn['text']}"
            if turn.get("blip_caption"):
                text += f" [shares a photo of {turn['blip_caption']}]"
            records.append(
                MemoryRecord(
                    id=f"{conv['sample_id']}-{turn['dia_id']}",
                    kind="episodic",
                    user_id=user,
                    text=text,
                    source_text=turn["text"],
                    session_id=f"{conv['sample_id']}/session_{s}",
                    turn=ti,
                    # turns of a session are a few seconds apart; keeps their order in time
                    created_at=when + ti,
                    importance=0.5,
                    evidence=(turn["dia_id"],),
                    context=previous if context else "",
                )
            )
            previous = text
    questions = []
    for qi, q in enumerate(conv["qa"]):
        qid = question_id(conv["sample_id"], qi)
        evidence = fixes.get((ci, qi)) or [
            e for item in q.get("evidence", []) for e in _EVIDENCE.findall(item)
        ]
        answer = q.get("answer", q.get("adversarial_answer", ""))
        questions.append(Question(qid, user, q["question"], str(answer), tuple(evidence), int(q["category"])))
    return Conversation(conv["sample_id"], user, tuple(records), tuple(questions))


def first_sessions(conv: Conversation, n: int) -> Conversation:
    """The conversation cut after session ``n``, keeping only questions answerable from those sessions."""
    keep = {f"D{s}" for s in range(1, n + 1)}
    records = tuple(r for r in conv.records if r.evidence[0].split(":")[0] in keep)
    questions = tuple(
        q for q in conv.questions if q.evidence and all(e.split(":")[0] in keep for e in q.evidence)
    )
    return Conversation(conv.sample_id, conv.user_id, records, questions)
