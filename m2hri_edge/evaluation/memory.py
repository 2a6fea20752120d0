"""``m2hri eval memory``: LoCoMo evidence recall and answer F1 through an agent's real memory.

Ingest path (documented, not the controller): every LoCoMo dialogue turn becomes one episodic memory
(:mod:`m2hri_edge.evaluation.locomo`), stored with :meth:`AgentMemory.ingest` into the same stores, embedder
and indexes the session uses.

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
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

from m2hri_edge.datafiles import DataFileError, add_file_options, choose_inputs
from m2hri_edge.evaluation.locomo import (
    AUDIT_FILE,
    CATEGORIES,
    LOCOMO_FILE,
    Conversation,
    Question,
    load_locomo,
)
from m2hri_edge.memory.retrieval import MODES

if TYPE_CHECKING:
    from m2hri_edge.config import EmbedConfig, LLMConfig, MemoryConfig

_NO_ANSWER = "not mentioned"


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
    tally = _Tally()
    log: AnswerLog | None = None
    with tempfile.TemporaryDirectory(prefix="m2hri-locomo-", dir=data_dir) as tmp:
        cfg = dataclasses.replace(cfg, long_term=True, data_dir=tmp, fsync=False, snapshot_every=1_000_000)
        t0 = time.perf_counter()
        memory = AgentMemory("locomo", cfg, embedder=embedder, chat=None, session_id="locomo")
        try:
            n_mem = sum(memory.ingest(list(c.records)) for c in conversations)
            ingest_s = time.perf_counter() - t0
            log = AnswerLog(answers_path) if chat is not None else None
            answering = (None if log is None
                         else _Answering(chat, log, answer_modes, answer_k, answer_budget_s))
            for conv in conversations:
                qs = [q for q in conv.questions if q.evidence][: limit or None]
                _measure(memory, embedder, qs, tally, modes=modes, ks=ks,
                         answering=answering, answered=_spread(len(qs), answer_limit))
        finally:
            memory.close()
            if log is not None:
                log.close()
    return _summary(tally, conversations=len(conversations), memories=n_mem, ingest_s=ingest_s)


def _category_keys(q: Question) -> tuple[str, ...]:
    """The rows a question's figures count in: its category, all, and all but adversarial."""
    cat = CATEGORIES.get(q.category, str(q.category))
    return (cat, "all") + (("all_but_adversarial",) if q.category != 5 else ())


def _rows() -> dict[str, dict[str, list[float]]]:
    return defaultdict(lambda: defaultdict(list))


@dataclass
class _Tally:
    """What a run measures, question by question."""

    # "<mode>@<k>" -> category row -> evidence recall of each question
    recall: dict[str, dict[str, list[float]]] = field(default_factory=_rows)
    latencies: list[float] = field(default_factory=list)  # hybrid searches, seconds
    # answer mode -> category row -> F1 of each answer
    f1: dict[str, dict[str, list[float]]] = field(default_factory=_rows)
    answer_s: list[float] = field(default_factory=list)  # model time of each answer produced in this run
    left: int = 0  # answers not asked for lack of time budget
    questions: int = 0


@dataclass(frozen=True)
class _Answering:
    """How the chat model answers: from which retrieval modes and memories, within which time budget."""

    chat: Any
    log: AnswerLog
    modes: Sequence[str]
    k: int
    budget_s: float | None


def _measure(memory: Any, embedder: Any, qs: Sequence[Question], tally: _Tally, *, modes: Sequence[str],
             ks: Sequence[int], answering: _Answering | None, answered: set[int]) -> None:
    """Evidence recall of one conversation's questions, and the answers of those in ``answered``."""
    # one batch for all queries; the timed searches below then measure retrieval alone
    qvecs = embedder.embed([q.text for q in qs]) if qs else []
    for qi, q in enumerate(qs):
        tally.questions += 1
        keys = _category_keys(q)
        for mode in modes:
            start = time.perf_counter()
            hits = memory.search(q.text, q.user_id, k=max(ks), mode=mode, query_vec=qvecs[qi])
            if mode == "hybrid":
                tally.latencies.append(time.perf_counter() - start)
            for k in ks:
                r = evidence_recall([h.provenance["evidence"] for h in hits[:k]], q.evidence)
                for key in keys:
                    tally.recall[f"{mode}@{k}"][key].append(r)
        if answering is not None and qi in answered:
            _answer(memory, q, qvecs[qi], answering, tally)


def _answer(memory: Any, q: Question, qvec: Any, answering: _Answering, tally: _Tally) -> None:
    """Scores the model's answer to one question from each answer mode; a stored answer is reused."""
    for mode in answering.modes:
        row = answering.log.done.get((q.qid, mode))
        if row is None and answering.budget_s is not None and sum(tally.answer_s) >= answering.budget_s:
            tally.left += 1
            continue
        if row is None:
            hits = memory.search(q.text, q.user_id, k=answering.k, mode=mode, query_vec=qvec)
            start = time.perf_counter()
            pred = generate_answer(answering.chat, q.text, hits)
            seconds = time.perf_counter() - start
            tally.answer_s.append(seconds)
            row = {"qid": q.qid, "mode": mode, "category": q.category, "question": q.text,
                   "answer": q.answer, "prediction": pred, "seconds": round(seconds, 2),
                   "f1": answer_f1(pred, q.answer, q.category)}
            answering.log.write(row)
        for key in _category_keys(q):
            tally.f1[mode][key].append(float(row["f1"]))


def _means(rows: dict[str, dict[str, list[float]]]) -> dict[str, dict[str, float]]:
    """Each row's mean, to four places, categories in order."""
    return {key: {cat: round(sum(v) / len(v), 4) for cat, v in sorted(cats.items())}
            for key, cats in rows.items()}


def _summary(tally: _Tally, *, conversations: int, memories: int, ingest_s: float) -> dict[str, Any]:
    """The figures of a run, as :func:`evaluate` returns them."""
    latencies = sorted(tally.latencies)

    def pct(p: float) -> float:
        return latencies[min(len(latencies) - 1, int(p * len(latencies)))] * 1000 if latencies else 0.0

    out: dict[str, Any] = {
        "conversations": conversations,
        "memories": memories,
        "questions": tally.questions,
        "ingest_s": round(ingest_s, 2),
        # retrieval after the query is embedded (embedding one query adds ~10 ms on 2 CPU cores)
        "hybrid_search_ms": {"p50": round(pct(0.5), 2), "p95": round(pct(0.95), 2)},
        "evidence_recall": _means(tally.recall),
        "counts": {cat: len(v) for cat, v in sorted(next(iter(tally.recall.values()), {}).items())},
    }
    if tally.f1:
        answer_s = tally.answer_s
        out["answer_f1"] = _means(tally.f1)
        out["answered"] = {cat: len(v) for cat, v in sorted(next(iter(tally.f1.values())).items())}
        # model time of the answers produced in this run (resumed ones are not timed again)
        out["answer_s"] = {"new": len(answer_s),
                           "mean": round(sum(answer_s) / len(answer_s), 2) if answer_s else None,
                           "left_for_a_resumed_run": tally.left}
    return out


def format_table(result: dict[str, Any]) -> str:
    """The evidence recall figures as a Markdown table (rows: mode@k, columns: category)."""
    recall = result["evidence_recall"]
    cats = [c for c in (*CATEGORIES.values(), "all_but_adversarial", "all")
            if any(c in v for v in recall.values())]
    lines = ["| retrieval | " + " | ".join(cats) + " |", "|---" * (len(cats) + 1) + "|"]
    for key in sorted(recall, key=lambda s: (s.split("@")[0] != "dense", s.split("@")[0] != "lexical", s)):
        lines.append(
            f"| {key} | " + " | ".join(f"{recall[key].get(c, float('nan')):.3f}" for c in cats) + " |"
        )
    counts = result.get("counts", {})
    lines.append("| questions | " + " | ".join(str(counts.get(c, 0)) for c in cats) + " |")
    answered = result.get("answered", {})
    for mode, f1 in result.get("answer_f1", {}).items():
        lines.append(
            f"| answer F1 ({mode}) | " + " | ".join(f"{f1[c]:.3f}" if c in f1 else "" for c in cats) + " |"
        )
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
    p = eval_subparsers.add_parser(
        "memory", help="LoCoMo evidence recall@k (dense, lexical, hybrid) and answer F1"
    )
    p.add_argument(
        "--data", type=Path, default=None, help=f"a folder holding {LOCOMO_FILE} (the eval/memory layout)"
    )
    add_file_options(
        p,
        (
            ("--locomo", "locomo", "LoCoMo conversations and questions, JSON"),
            ("--audit", "audit", f"a LoCoMo audit, JSON; implies --audited ({AUDIT_FILE} in --data)"),
        ),
    )
    p.add_argument("--config", default=None, help="config naming the embedder, chat model and memory weights")
    p.add_argument("--limit", type=int, default=None, help="questions per conversation (quick run)")
    p.add_argument("--mode", choices=(*MODES, "all"), default="all", help="retrieval mode(s) to measure")
    p.add_argument("--audited", action="store_true", help="use the audit file's corrected evidence")
    p.add_argument(
        "--no-context", action="store_true", help="index each turn without the previous one (ablation)"
    )
    p.add_argument(
        "--answers",
        type=int,
        default=0,
        metavar="N",
        help="also answer N questions per conversation with the chat model and score LoCoMo F1",
    )
    p.add_argument(
        "--answer-modes",
        default="hybrid",
        help="comma-separated retrieval modes the model answers from (hybrid,dense,lexical)",
    )
    p.add_argument(
        "--results",
        type=Path,
        default=None,
        help="JSONL file the answers are appended to as they come; a rerun resumes from it",
    )
    p.add_argument(
        "--answer-budget-s",
        type=float,
        default=None,
        help="start no new answer after this many seconds of model time (resume later with --results)",
    )
    p.add_argument("--json", type=Path, default=None, help="write the figures as JSON here")
    p.set_defaults(func=_main)
    sc = eval_subparsers.add_parser(
        "memory-scenario", help="share of a scenario's checks.recall words that memory recall brings back"
    )
    sc.add_argument(
        "--script", required=True, type=Path, help="scenario YAML (e.g. scenarios/memory_preferences.yaml)"
    )
    sc.add_argument(
        "--config", default=None, help="config naming the embedder, chat model and memory settings"
    )
    sc.add_argument(
        "--controller", action="store_true", help="store through the LLM controller (else episodes only)"
    )
    sc.add_argument("--limit", type=int, default=None, help="first N users only")
    sc.add_argument("--json", type=Path, default=None, help="write the figures as JSON here")
    sc.set_defaults(func=_scenario_main)


def _locomo_inputs(args: argparse.Namespace) -> tuple[Path, Path | None]:
    """The LoCoMo file (--locomo, else --data's) and the audit (--audit, else --data's with --audited)."""
    wanted = {"locomo": LOCOMO_FILE, **({"audit": AUDIT_FILE} if args.audited or args.audit else {})}
    found, _ = choose_inputs(
        args.data,
        {"locomo": args.locomo, "audit": args.audit},
        wanted,
        {"locomo": "--locomo", "audit": "--audit"},
    )
    for key in wanted:
        if key not in found:
            raise DataFileError(
                f"{'--audited needs' if key == 'audit' else 'needs'} {wanted[key]} in --data, "
                f"or --{key} FILE" + (f" ({args.data} lacks it)" if args.data else "")
            )
    return found["locomo"], found.get("audit")


def _sections(config: str | None) -> tuple[EmbedConfig, LLMConfig, MemoryConfig]:
    """The embedder, chat model and memory sections of ``config``, or their defaults without one."""
    from m2hri_edge.config import EmbedConfig, LLMConfig, MemoryConfig, load_config

    if config:
        app = load_config(config)
        return app.embed, app.llm, app.memory
    return EmbedConfig(), LLMConfig(), MemoryConfig()


def _main(args: argparse.Namespace) -> int:
    from m2hri_edge.backends.factory import make_chat_backend, make_embedder

    try:
        data, audit = _locomo_inputs(args)
    except DataFileError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    embed_cfg, llm_cfg, mem_cfg = _sections(args.config)
    answer_modes = tuple(m.strip() for m in args.answer_modes.split(",") if m.strip())
    bad = [m for m in answer_modes if m not in MODES]
    if bad or not answer_modes:
        print(
            f"error: --answer-modes {args.answer_modes!r}: use modes from {', '.join(MODES)}", file=sys.stderr
        )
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
        conversations,
        embedder=embedder,
        modes=modes,
        limit=args.limit,
        chat=chat,
        answer_limit=args.answers or None,
        memory_cfg=mem_cfg,
        answer_modes=answer_modes,
        answers_path=args.results,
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

    if not args.script.is_file():
        print(f"error: --script {args.script} not found", file=sys.stderr)
        return 2
    embed_cfg, llm_cfg, mem_cfg = _sections(args.config)
    chat = make_chat_backend(llm_cfg) if args.controller else None
    start = time.perf_counter()
    result = scenario_recall(
        args.script, embedder=make_embedder(embed_cfg), chat=chat, memory_cfg=mem_cfg, limit=args.limit
    )
    result["seconds"] = round(time.perf_counter() - start, 1)
    if chat is not None:
        result["chat_model"] = llm_cfg.model
    print(json.dumps(result, indent=1))
    if args.json:
        args.json.write_text(json.dumps(result, indent=2) + "\n", encoding="utf-8")
    return 0
