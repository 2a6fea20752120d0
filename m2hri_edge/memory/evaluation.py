"""``m2hri eval memory``: LoCoMo evidence recall and answer F1 through an agent's real memory.

Ingest path (documented, not the controller): every LoCoMo dialogue turn becomes one episodic memory
of the conversation's user scope (``<sample_id>:<speaker_a>``), stored with :meth:`AgentMemory.ingest`
into the same stores, embedder and indexes the session uses. The memory text is ``"<speaker>: <text>"``
(plus ``[shares a photo of <caption>]`` when the turn shared an image, as LoCoMo's own baselines do); the
previous turn is indexed with it as hidden context, so a reply like "Yes, last Saturday!" can be found by
what it answers. Each memory cites exactly its own dialogue id, so recall is measured per turn.

Evidence recall@k: for each question, the share of its evidence turns among the top-k memories' cited
turns, averaged per category. Answer F1 (``--answers``): the chat model answers from the top-k memories;
scored with LoCoMo's token F1 (normalized, Porter-stemmed tokens; multi-hop answers split at commas;
adversarial questions count as right when the model says the information is not available).
"""

from __future__ import annotations

import argparse
import json
import re
import string
import sys
import tempfile
import time
from collections import Counter, defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from m2hri_edge.datafiles import DataFileError, add_file_options, choose_inputs, read_json
from m2hri_edge.memory.records import MemoryRecord
from m2hri_edge.memory.retrieval import MODES

CATEGORIES = {1: "multi_hop", 2: "temporal", 3: "open_domain", 4: "single_hop", 5: "adversarial"}
_EVIDENCE = re.compile(r"D\d+:\d+")
_NO_ANSWER = "not mentioned"
LOCOMO_FILE, AUDIT_FILE = "locomo_dev.json", "locomo_audit_dev.json"
_AUDIT_ID = re.compile(r"locomo_(\d+)_qa(\d+)")
# sample ids of the full LoCoMo (locomo10.json) in its order: the audit's locomo_<n> is the n-th of these
LOCOMO10 = ("conv-26", "conv-30", "conv-41", "conv-42", "conv-43", "conv-44", "conv-47", "conv-48", "conv-49", "conv-50")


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
    """The id LoCoMo's audit uses: ``locomo_<conversation in the full LoCoMo>_qa<question>``, whatever the split."""
    if sample_id in LOCOMO10:
        return f"locomo_{LOCOMO10.index(sample_id)}_qa{qi}"
    return f"{sample_id}_qa{qi}"


def _same_question(a: str, b: str) -> bool:
    return " ".join(a.split()).casefold() == " ".join(b.split()).casefold()


def _audit_target(item: Any, where: str, data: list[dict[str, Any]], path: Path) -> tuple[int, int]:
    """(conversation, question) positions in ``data`` of one audit entry; ValueError when it matches nothing."""
    if not isinstance(item, dict) or not isinstance(item.get("question"), str):
        raise ValueError(f"{where}: expected an object with a question_id and a question")
    m = _AUDIT_ID.fullmatch(str(item.get("question_id", "")))
    if m is None:
        raise ValueError(f"{where}: question_id {item.get('question_id')!r} is not locomo_<conversation>_qa<n>")
    conv_n, hint = int(m.group(1)), int(m.group(2))
    if conv_n >= len(LOCOMO10):
        raise ValueError(f"{where}: LoCoMo has {len(LOCOMO10)} conversations, there is no locomo_{conv_n}")
    sample = LOCOMO10[conv_n]
    positions = [ci for ci, conv in enumerate(data) if conv.get("sample_id") == sample]
    if not positions:
        raise ValueError(f"{where}: it corrects conversation {sample}, which is not in {path}; "
                         f"use the audit file that goes with this data")
    ci = positions[0]
    matches = [qi for qi, q in enumerate(data[ci]["qa"]) if _same_question(str(q.get("question", "")), item["question"])]
    if not matches:
        raise ValueError(f"{where}: no question of {sample} in {path} reads {item['question'][:80]!r}")
    if hint in matches:
        return ci, hint
    if len(matches) > 1:
        raise ValueError(f"{where}: {sample} asks {item['question'][:80]!r} at questions {matches}, none at {hint}")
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
        if not isinstance(evidence, list) or not all(isinstance(e, str) and _EVIDENCE.fullmatch(e) for e in evidence):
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
            raise DataFileError(f"{path}: conversation {ci} ({conv['sample_id']}): {what}; "
                                "expected LoCoMo's layout (turns with speaker, dia_id, text)") from None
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


def _conversation(conv: dict[str, Any], ci: int, fixes: dict[tuple[int, int], list[str]],
                  context: bool) -> Conversation:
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
        evidence = fixes.get((ci, qi)) or [e for item in q.get("evidence", []) for e in _EVIDENCE.findall(item)]
        answer = q.get("answer", q.get("adversarial_answer", ""))
        questions.append(Question(qid, user, q["question"], str(answer), tuple(evidence), int(q["category"])))
    return Conversation(conv["sample_id"], user, tuple(records), tuple(questions))


def first_sessions(conv: Conversation, n: int) -> Conversation:
    """The conversation cut after session ``n``, keeping only questions answerable from those sessions."""
    keep = {f"D{s}" for s in range(1, n + 1)}
    records = tuple(r for r in conv.records if r.evidence[0].split(":")[0] in keep)
    questions = tuple(q for q in conv.questions if q.evidence and all(e.split(":")[0] in keep for e in q.evidence))
    return Conversation(conv.sample_id, conv.user_id, records, questions)


def evidence_recall(retrieved: Sequence[Iterable[str]], evidence: Sequence[str]) -> float:
    """Share of ``evidence`` turns cited by the retrieved memories."""
    gold = set(evidence)
    if not gold:
        return float("nan")
    cited = {e for hit in retrieved for e in hit}
    return len(gold & cited) / len(gold)


# ---------------------------------------------------------------------------------- LoCoMo's token F1
def _normalize(text: str) -> str:
    text = str(text).lower().replace(",", "")
    text = "".join(ch for ch in text if ch not in set(string.punctuation))
    text = re.sub(r"\b(a|an|the|and)\b", " ", text)
    return " ".join(text.split())


def token_f1(prediction: str, truth: str) -> float:
    """LoCoMo's F1 of normalized, Porter-stemmed tokens."""
    from nltk.stem import PorterStemmer

    ps = PorterStemmer()
    pred = [ps.stem(w) for w in _normalize(prediction).split()]
    gold = [ps.stem(w) for w in _normalize(truth).split()]
    common = Counter(pred) & Counter(gold)
    same = sum(common.values())
    if not same:
        return 0.0
    p, r = same / len(pred), same / len(gold)
    return 2 * p * r / (p + r)


def answer_f1(prediction: str, answer: str, category: int) -> float:
    """LoCoMo's per-category answer score."""
    if category == 5:
        low = prediction.lower()
        return 1.0 if ("no information available" in low or _NO_ANSWER in low) else 0.0
    if category == 3:
        answer = answer.split(";")[0].strip()
    if category == 1:
        preds = [p.strip() for p in prediction.split(",")]
        golds = [g.strip() for g in answer.split(",")]
        return sum(max(token_f1(p, g) for p in preds) for g in golds) / len(golds)
    return token_f1(prediction, answer)


_ANSWER_SYSTEM = (
    "You answer questions about past conversations using only the memories given. Answer in a few words "
    f"(a name, a date, a short phrase). If the memories do not contain the answer, say \"{_NO_ANSWER}\"."
)


def generate_answer(chat: Any, question: str, hits: Sequence[Any], *, max_tokens: int = 32) -> str:
    """The chat model's short answer from retrieved memories (dated, one per line)."""
    from m2hri_edge.backends.base import Message

    lines = []
    for h in hits:
        when = h.provenance.get("created_at")
        day = datetime.fromtimestamp(float(when), tz=UTC).strftime("%d %B %Y") if when else ""
        lines.append(f"[{day}] {h.text}")
    prompt = "Memories:\n" + "\n".join(lines) + f"\n\nQuestion: {question}\nShort answer:"
    result = chat.chat([Message("system", _ANSWER_SYSTEM), Message("user", prompt)], max_tokens=max_tokens)
    return result.text.strip().splitlines()[0] if result.text.strip() else ""


# -------------------------------------------------------------------------------------- the evaluation
def _spread(n: int, limit: int | None) -> set[int]:
    """``limit`` question indices out of ``n``, evenly spaced: LoCoMo lists its questions grouped by
    category, so the first ones would be nearly all multi-hop and temporal."""
    if limit is None or limit >= n:
        return set(range(n))
    return {i * n // limit for i in range(limit)}


class AnswerLog:
    """Answers written one JSON line each as they are produced, so an interrupted run resumes.

    A run skips every (question, mode) already in the file and counts its stored score; a line cut by
    the interruption is ignored (that one answer is asked again).
    """

    def __init__(self, path: Path | None) -> None:
        self.path = path
        self.done: dict[tuple[str, str], dict[str, Any]] = {}
        text = path.read_text(encoding="utf-8") if path is not None and path.is_file() else ""
        if text:
            for line in text.splitlines():
                try:
                    row = json.loads(line)
                    self.done[(row["qid"], row["mode"])] = row
                except (json.JSONDecodeError, KeyError, TypeError):
                    continue
        self._file = path.open("a", encoding="utf-8") if path is not None else None
        if self._file is not None and text and not text.endswith("\n"):
            self._file.write("\n")  # the cut line stays on its own, unread

    def write(self, row: dict[str, Any]) -> None:
        self.done[(row["qid"], row["mode"])] = row
        if self._file is not None:
            self._file.write(json.dumps(row) + "\n")
            self._file.flush()

    def close(self) -> None:
        if self._file is not None:
            self._file.close()


def evaluate(
    conversations: Sequence[Conversation],
    *,
    embedder: Any,
    modes: Sequence[str] = MODES,
    ks: Sequence[int] = (5, 10),
    limit: int | None = None,
    chat: Any = None,
    answer_k: int = 10,
    answer_limit: int | None = None,
    memory_cfg: Any = None,
    data_dir: str | Path | None = None,
    answer_modes: Sequence[str] = ("hybrid",),
    answers_path: Path | None = None,
    answer_budget_s: float | None = None,
) -> dict[str, Any]:
    """Ingests the conversations into one agent's memory and measures retrieval (and answers).

    Args:
        conversations: from :func:`load_locomo`.
        embedder: the sentence embedder (the session's real one for reported figures).
        modes: retrieval modes to compare.
        ks: cut-offs for evidence recall.
        limit: questions per conversation (quick run).
        chat: when given, answers the questions from hybrid retrieval and scores LoCoMo F1.
        answer_k: memories the model answers from.
        answer_limit: questions per conversation answered by the model, evenly spread over its list.
        memory_cfg: a :class:`MemoryConfig` (its ranking weights are used); long_term is forced on.
        data_dir: where the temporary memory is written (a fresh temporary folder by default).
        answer_modes: the retrieval modes the model answers from.
        answers_path: a JSONL file of answers, appended as they come; answers already in it are reused.
        answer_budget_s: no new answer is started after this many seconds of answering (a resumed run
            with the same ``answers_path`` goes on from there).
    """
    import dataclasses

    from m2hri_edge.config import MemoryConfig
    from m2hri_edge.memory.api import AgentMemory

    cfg = memory_cfg or MemoryConfig()
    with tempfile.TemporaryDirectory(prefix="m2hri-locomo-", dir=data_dir) as tmp:
        cfg = dataclasses.replace(cfg, long_term=True, data_dir=tmp, fsync=False, snapshot_every=1_000_000)
        t0 = time.perf_counter()
        memory = AgentMemory("locomo", cfg, embedder=embedder, chat=None, session_id="locomo")
        try:
            n_mem = sum(memory.ingest(list(c.records)) for c in conversations)
            ingest_s = time.perf_counter() - t0
            per: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
            latencies: list[float] = []
            answers: dict[str, dict[str, list[float]]] = defaultdict(lambda: defaultdict(list))
            answer_s: list[float] = []
            left = 0  # answers not asked for lack of time budget
            log = AnswerLog(answers_path) if chat is not None else None
            n_q = 0
            kmax = max(ks)
            for conv in conversations:
                qs = [q for q in conv.questions if q.evidence][: limit or None]
                # one batch for all queries; the timed searches below then measure retrieval alone
                qvecs = embedder.embed([q.text for q in qs]) if qs else None
                answered = _spread(len(qs), answer_limit)
                for qi, q in enumerate(qs):
                    n_q += 1
                    cat = CATEGORIES.get(q.category, str(q.category))
                    for mode in modes:
                        start = time.perf_counter()
                        hits = memory.search(q.text, q.user_id, k=kmax, mode=mode, query_vec=qvecs[qi])  # type: ignore[arg-type,index]
                        if mode == "hybrid":
                            latencies.append(time.perf_counter() - start)
                        for k in ks:
                            r = evidence_recall([h.provenance["evidence"] for h in hits[:k]], q.evidence)
                            per[f"{mode}@{k}"][cat].append(r)
                            per[f"{mode}@{k}"]["all"].append(r)
                            if q.category != 5:
                                per[f"{mode}@{k}"]["all_but_adversarial"].append(r)
                    if log is None or qi not in answered:
                        continue
                    for mode in answer_modes:
                        row = log.done.get((q.qid, mode))
                        if row is None and answer_budget_s is not None and sum(answer_s) >= answer_budget_s:
                            left += 1
                            continue
                        if row is None:
                            hits = memory.search(q.text, q.user_id, k=answer_k, mode=mode, query_vec=qvecs[qi])  # type: ignore[arg-type,index]
                            start = time.perf_counter()
                            pred = generate_answer(chat, q.text, hits)
                            seconds = time.perf_counter() - start
                            answer_s.append(seconds)
                            row = {"qid": q.qid, "mode": mode, "category": q.category, "question": q.text,
                                   "answer": q.answer, "prediction": pred, "seconds": round(seconds, 2),
                                   "f1": answer_f1(pred, q.answer, q.category)}
                            log.write(row)
                        for key in (cat, "all") + (("all_but_adversarial",) if q.category != 5 else ()):
                            answers[mode][key].append(float(row["f1"]))
        finally:
            memory.close()
            if log is not None:
                log.close()
    latencies.sort()

    def pct(p: float) -> float:
        return latencies[min(len(latencies) - 1, int(p * len(latencies)))] * 1000 if latencies else 0.0

    return {
        "conversations": len(conversations),
        "memories": n_mem,
        "questions": n_q,
        "ingest_s": round(ingest_s, 2),
        # retrieval after the query is embedded (embedding one query adds ~10 ms on 2 CPU cores)
        "hybrid_search_ms": {"p50": round(pct(0.5), 2), "p95": round(pct(0.95), 2)},
        "evidence_recall": {
            key: {cat: round(sum(v) / len(v), 4) for cat, v in sorted(cats.items())} for key, cats in per.items()
        },
        "counts": {cat: len(v) for cat, v in sorted(next(iter(per.values()), {}).items())},
        **(
            {"answer_f1": {mode: {cat: round(sum(v) / len(v), 4) for cat, v in sorted(cats.items())}
                           for mode, cats in answers.items()},
             "answered": {cat: len(v) for cat, v in sorted(next(iter(answers.values())).items())},
             # model time of the answers produced in this run (resumed ones are not timed again)
             "answer_s": {"new": len(answer_s), "mean": round(sum(answer_s) / len(answer_s), 2) if answer_s else None,
                          "left_for_a_resumed_run": left}}
            if answers
            else {}
        ),
    }


def format_table(result: dict[str, Any]) -> str:
    """The evidence recall figures as a Markdown table (rows: mode@k, columns: category)."""
    recall = result["evidence_recall"]
    cats = [c for c in (*CATEGORIES.values(), "all_but_adversarial", "all") if any(c in v for v in recall.values())]
    lines = ["| retrieval | " + " | ".join(cats) + " |", "|---" * (len(cats) + 1) + "|"]
    for key in sorted(recall, key=lambda s: (s.split("@")[0] != "dense", s.split("@")[0] != "lexical", s)):
        lines.append(f"| {key} | " + " | ".join(f"{recall[key].get(c, float('nan')):.3f}" for c in cats) + " |")
    counts = result.get("counts", {})
    lines.append("| questions | " + " | ".join(str(counts.get(c, 0)) for c in cats) + " |")
    answered = result.get("answered", {})
    for mode, f1 in result.get("answer_f1", {}).items():
        lines.append(f"| answer F1 ({mode}) | " + " | ".join(f"{f1[c]:.3f}" if c in f1 else "" for c in cats) + " |")
    if answered:
        lines.append("| answered | " + " | ".join(str(answered.get(c, 0)) for c in cats) + " |")
    return "\n".join(lines)


# ------------------------------------------------------------------------------ scripted preference recall
def scenario_recall(
    path: str | Path,
    *,
    embedder: Any,
    chat: Any = None,
    memory_cfg: Any = None,
    limit: int | None = None,
    agent: str = "Nova",
) -> dict[str, Any]:
    """Memory's share of a scenario's ``checks.recall`` words: does recall put them in the planner's prompt?

    Each session is stored (through :meth:`AgentMemory.remember`, so through the controller when ``chat`` is
    given, episodes only otherwise) and the memory closed, as a process ending would; the next session
    reopens it and, for each turn with checks, looks for every expected word in the rendered recall. This
    is the memory half of the scenario: the planner must still use what it is given. With few memories per
    user a top-5 recall returns nearly all of them, so the rates at k=1 and k=2 are reported too.
    """
    import dataclasses

    import yaml

    from m2hri_edge.config import MemoryConfig
    from m2hri_edge.memory.api import open_memory
    from m2hri_edge.memory.records import MemoryTurn, asks_about_user, render_hits
    from m2hri_edge.types import Observation

    doc = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
    sessions = doc.get("sessions") or [{"user_id": "participant", "turns": doc.get("turns", [])}]
    overrides = (doc.get("config_overrides") or {}).get("memory", {})
    base = dataclasses.replace(memory_cfg or MemoryConfig(), **overrides)
    ks = sorted({1, 2, base.top_k})
    found = dict.fromkeys(ks, 0)
    expected = 0
    misses: list[str] = []
    users_seen: list[str] = []
    with tempfile.TemporaryDirectory(prefix="m2hri-scenario-") as tmp:
        cfg = dataclasses.replace(base, data_dir=tmp)
        for si, session in enumerate(sessions):
            user = session["user_id"]
            if user not in users_seen:
                users_seen.append(user)
            if limit is not None and len(users_seen) > limit:
                break
            memory = open_memory(agent, cfg, embedder=embedder, chat=chat, session_id=f"s{si}")
            try:
                for ti, turn in enumerate(session["turns"]):
                    words = (turn.get("checks") or {}).get("recall") or []
                    if words:
                        obs = Observation(agent=agent, turn=ti, user_id=user, text=turn["say"])
                        hits = memory.recall(obs, k=max(ks), about_user=asks_about_user(turn["say"]))
                        for w in words:
                            expected += 1
                            for k in ks:
                                if w.casefold() in render_hits(hits[:k]).casefold():
                                    found[k] += 1
                                elif k == base.top_k:
                                    misses.append(f"{user}: {turn['say']!r} -> {w!r} not recalled")
                    memory.remember(MemoryTurn(user, f"s{si}", ti, turn["say"]))
                memory.flush(600)
            finally:
                memory.close(600)
    return {
        "scenario": str(path),
        "long_term": cfg.long_term,
        "controller": "llm" if chat is not None else "episodes only",
        "users": min(len(users_seen), limit or len(users_seen)),
        "expected": expected,
        "top_k": base.top_k,
        "recalled": found[base.top_k],
        "recall_rate": round(found[base.top_k] / expected, 4) if expected else None,
        # stricter: is the preference in the first one or two memories?
        "recall_rate_at": {str(k): round(found[k] / expected, 4) if expected else None for k in ks},
        "misses": misses,
    }


# ------------------------------------------------------------------------------------------------ CLI
def register_eval(eval_subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Adds ``m2hri eval memory`` to the ``eval`` command group."""
    p = eval_subparsers.add_parser("memory", help="LoCoMo evidence recall@k (dense, lexical, hybrid) and answer F1")
    p.add_argument("--data", type=Path, default=None, help=f"a folder holding {LOCOMO_FILE} (the eval/memory layout)")
    add_file_options(p, (("--locomo", "locomo", "LoCoMo conversations and questions, JSON"),
                         ("--audit", "audit", f"a LoCoMo audit, JSON; implies --audited ({AUDIT_FILE} in --data)")))
    p.add_argument("--config", default=None, help="config naming the embedder, chat model and memory weights")
    p.add_argument("--limit", type=int, default=None, help="questions per conversation (quick run)")
    p.add_argument("--mode", choices=(*MODES, "all"), default="all", help="retrieval mode(s) to measure")
    p.add_argument("--audited", action="store_true", help="use the audit file's corrected evidence")
    p.add_argument("--no-context", action="store_true", help="index each turn without the previous one (ablation)")
    p.add_argument("--answers", type=int, default=0, metavar="N",
                   help="also answer N questions per conversation with the chat model and score LoCoMo F1")
    p.add_argument("--answer-modes", default="hybrid",
                   help="comma-separated retrieval modes the model answers from (hybrid,dense,lexical)")
    p.add_argument("--results", type=Path, default=None,
                   help="JSONL file the answers are appended to as they come; a rerun resumes from it")
    p.add_argument("--answer-budget-s", type=float, default=None,
                   help="start no new answer after this many seconds of model time (resume later with --results)")
    p.add_argument("--json", type=Path, default=None, help="write the figures as JSON here")
    p.set_defaults(func=_main)
    sc = eval_subparsers.add_parser(
        "memory-scenario", help="share of a scenario's checks.recall words that memory recall brings back"
    )
    sc.add_argument("--script", required=True, type=Path, help="scenario YAML (e.g. scenarios/memory_preferences.yaml)")
    sc.add_argument("--config", default=None, help="config naming the embedder, chat model and memory settings")
    sc.add_argument("--controller", action="store_true", help="store through the LLM controller (else episodes only)")
    sc.add_argument("--limit", type=int, default=None, help="first N users only")
    sc.add_argument("--json", type=Path, default=None, help="write the figures as JSON here")
    sc.set_defaults(func=_scenario_main)


def _locomo_inputs(args: argparse.Namespace) -> tuple[Path, Path | None]:
    """The LoCoMo file (--locomo, else --data's) and the audit file (--audit, else --data's with --audited)."""
    wanted = {"locomo": LOCOMO_FILE, **({"audit": AUDIT_FILE} if args.audited or args.audit else {})}
    found, _ = choose_inputs(args.data, {"locomo": args.locomo, "audit": args.audit}, wanted,
                             {"locomo": "--locomo", "audit": "--audit"})
    for key in wanted:
        if key not in found:
            raise DataFileError(f"{'--audited needs' if key == 'audit' else 'needs'} {wanted[key]} in --data, "
                                f"or --{key} FILE" + (f" ({args.data} lacks it)" if args.data else ""))
    return found["locomo"], found.get("audit")


def _main(args: argparse.Namespace) -> int:
    from m2hri_edge.backends.factory import make_chat_backend, make_embedder
    from m2hri_edge.config import EmbedConfig, LLMConfig, MemoryConfig, load_config

    try:
        data, audit = _locomo_inputs(args)
    except DataFileError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if args.config:
        app = load_config(args.config)
        embed_cfg, llm_cfg, mem_cfg = app.embed, app.llm, app.memory
    else:
        embed_cfg, llm_cfg, mem_cfg = EmbedConfig(), LLMConfig(), MemoryConfig()
    answer_modes = tuple(m.strip() for m in args.answer_modes.split(",") if m.strip())
    bad = [m for m in answer_modes if m not in MODES]
    if bad or not answer_modes:
        print(f"error: --answer-modes {args.answer_modes!r}: use modes from {', '.join(MODES)}", file=sys.stderr)
        return 2
    try:
        conversations = load_locomo(data, audited=audit, context=not args.no_context)
    except ValueError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    embedder = make_embedder(embed_cfg)
    chat = make_chat_backend(llm_cfg) if args.answers else None
    modes = MODES if args.mode == "all" else (args.mode,)
    start = time.perf_counter()
    result = evaluate(
        conversations, embedder=embedder, modes=modes, limit=args.limit, chat=chat,
        answer_limit=args.answers or None, memory_cfg=mem_cfg, answer_modes=answer_modes, answers_path=args.results,
        answer_budget_s=args.answer_budget_s,
    )
    result["seconds"] = round(time.perf_counter() - start, 1)
    result["inputs"] = {"locomo": str(data), "audit": str(audit) if audit else None}
    result["embedder"] = embedder.model_id
    if chat is not None:
        result["chat_model"] = llm_cfg.model
    print(format_table(result))
    print(json.dumps({k: v for k, v in result.items() if k != "evidence_recall"}, indent=1))
    if args.json:
        args.json.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    return 0


def _scenario_main(args: argparse.Namespace) -> int:
    from m2hri_edge.backends.factory import make_chat_backend, make_embedder
    from m2hri_edge.config import EmbedConfig, LLMConfig, MemoryConfig, load_config

    if not args.script.is_file():
        print(f"error: --script {args.script} not found", file=sys.stderr)
        return 2
    if args.config:
        app = load_config(args.config)
        embed_cfg, llm_cfg, mem_cfg = app.embed, app.llm, app.memory
    else:
        embed_cfg, llm_cfg, mem_cfg = EmbedConfig(), LLMConfig(), MemoryConfig()
    chat = make_chat_backend(llm_cfg) if args.controller else None
    start = time.perf_counter()
    result = scenario_recall(args.script, embedder=make_embedder(embed_cfg), chat=chat, memory_cfg=mem_cfg,
                             limit=args.limit)
    result["seconds"] = round(time.perf_counter() - start, 1)
    if chat is not None:
        result["chat_model"] = llm_cfg.model
    print(json.dumps(result, indent=1))
    if args.json:
        args.json.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    return 0
