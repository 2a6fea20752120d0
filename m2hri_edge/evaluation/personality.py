"""``m2hri eval personality``: validate the trait judges on eval/personality before the study uses them.

The data are 100 conversations with a chatbot prompted high or low on one Big Five domain, each
rated by a person on the BFI-XS. For every judge and trait this reports the AUC of the judge's
trait score for prompted high vs low (within that domain's conversations; it equals the accuracy of
picking the high bot from a random high/low pair, ties counting half, which is the study's
recognition task) and the Spearman correlation with the human rater's domain score (over all rated
conversations), beside the human raters' own AUC. The best trait score per trait on this dev split
is what :data:`m2hri_edge.study.judges.PREREGISTERED` froze.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
import time
from collections import defaultdict
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from m2hri_edge.datafiles import DataFileError, add_file_options, choose_inputs, read_json
from m2hri_edge.study.bfi_judge import BFI_XS, bfi_trait_scores
from m2hri_edge.study.judge_base import TRAITS, TraitJudge
from m2hri_edge.study.judges import (
    EMBED_JUDGES,
    JUDGE_NAMES,
    LEXICON_JUDGES,
    LLM_JUDGES,
    PREREGISTERED,
    make_judge,
)

DOMAINS = {"OPE": "O", "CON": "C", "EXT": "E", "AGR": "A", "NEU": "N"}
# the human raters' AUC for high vs low, as eval/personality/README.md states it
HUMAN_AUC_README = {"A": 0.96, "N": 0.73, "E": 0.63, "O": 0.59, "C": 0.53}
CONVERSATIONS = "conversations_inquiry.json"
RATINGS = "human_ratings_inquiry.csv"
# the judges that need no chat model: what `m2hri eval personality` validates unless told otherwise
DEFAULT_JUDGES = (*LEXICON_JUDGES, *EMBED_JUDGES)
# prompt room the llm-bfi judge leaves for instructions, the 15 items and the 15-field answer
_LLM_OVERHEAD_TOKENS = 700


class DataError(DataFileError):
    """A personality data file is missing or holds something unexpected."""


@dataclass(frozen=True)
class RatedBot:
    """One conversation: the bot's prompted domain and level, its lines, and the human's scores."""

    conversation_id: str
    tag: str
    trait: str
    level: str
    lines: tuple[str, ...]
    human: Mapping[str, float] | None


def _parse_tag(tag: object, where: str) -> tuple[str, str]:
    parts = str(tag).split("_")
    if len(parts) != 3 or parts[0] not in DOMAINS or parts[1] not in ("high", "low"):
        raise DataError(
            f"{where}: purposeId {tag!r} is not DOMAIN_high|low_N with DOMAIN one of {', '.join(DOMAINS)}"
        )
    return DOMAINS[parts[0]], parts[1]


def load_human_ratings(path: Path) -> dict[str, dict[str, float]]:
    """Tag -> the rater's BFI-XS domain scores, keyed as in :data:`BFI_XS` (checked by item text)."""
    if not path.is_file():
        raise DataError(f"{path}: no such file")
    try:
        with path.open(encoding="utf-8", newline="") as f:
            return _read_ratings(csv.reader(f), path)
    except (UnicodeDecodeError, csv.Error) as exc:
        raise DataError(f"{path}: not a UTF-8 CSV file of ratings ({exc})") from None


def _read_ratings(reader: Iterator[list[str]], path: Path) -> dict[str, dict[str, float]]:
    header = next(reader, None)
    if header is None or "Tag" not in header or "Level" not in header:
        raise DataError(f"{path}: expected a header with Tag and Level columns")
    first = header.index("Level") + 1
    items = header[first:first + len(BFI_XS)]
    for column, item in zip(items, BFI_XS, strict=False):
        if column.strip().rstrip(".").lower() != item.text.rstrip(".").lower():
            raise DataError(f"{path}: column {column!r} should be the BFI-XS item {item.text!r}")
    if len(items) != len(BFI_XS):
        raise DataError(f"{path}: expected {len(BFI_XS)} BFI-XS columns after Level, found {len(items)}")
    tag_at = header.index("Tag")
    ratings: dict[str, dict[str, float]] = {}
    for n, row in enumerate(reader, 2):
        if len(row) < max(tag_at + 1, first + len(BFI_XS)):
            raise DataError(f"{path}: line {n}: {len(row)} columns, the header has {len(header)}")
        try:
            answers = [int(v) for v in row[first:first + len(BFI_XS)]]
        except ValueError as exc:
            raise DataError(f"{path}: line {n}: a BFI-XS answer is not an integer ({exc})") from None
        ratings[row[tag_at]] = bfi_trait_scores(answers)
    return ratings


def load_rated_bots(data: Path, limit: int | None = None) -> list[RatedBot]:
    """The bots of an eval/personality folder, under its standard file names (see :func:`read_rated_bots`)."""
    conv_path, ratings_path = data / CONVERSATIONS, data / RATINGS
    for path in (conv_path, ratings_path):
        if not path.is_file():
            raise DataError(f"{path} not found; --data must be the eval/personality folder")
    return read_rated_bots(conv_path, ratings_path, limit)


def read_rated_bots(conversations: Path, ratings: Path | None, limit: int | None = None) -> list[RatedBot]:
    """Reads the conversations and (when given) the ratings; with ``limit``, the first N of an order that
    cycles through the ten domain/level groups, so a small slice still has high and low bots of each trait.

    Raises:
        DataError: a file is missing or not in its format (named, with the conversation or line).
    """
    by_tag = load_human_ratings(ratings) if ratings is not None else {}
    data = read_json(conversations, "conversations (an object of id -> turns)", expect=dict, error=DataError)
    bots: list[RatedBot] = []
    for conv_id, turns in data.items():
        where = f"{conversations}: conversation {conv_id}"
        if not isinstance(turns, list) or not all(isinstance(t, dict) for t in turns):
            raise DataError(f"{where}: expected a list of turns with role and text")
        system = [t for t in turns if t.get("role") == "system"]
        if not system or "purposeId" not in system[0]:
            raise DataError(f"{where}: has no system turn with a purposeId")
        tag = system[0]["purposeId"]
        trait, level = _parse_tag(tag, where)
        lines = tuple(str(t["text"]) for t in turns
                      if t.get("role") == "assistant" and str(t.get("text", "")).strip())
        if lines:
            bots.append(RatedBot(conv_id, tag, trait, level, lines, by_tag.get(tag)))
    return _stratified(bots)[:limit] if limit else _stratified(bots)


def _stratified(bots: list[RatedBot]) -> list[RatedBot]:
    groups: dict[tuple[str, str], list[RatedBot]] = defaultdict(list)
    for bot in sorted(bots, key=lambda b: (b.tag, b.conversation_id)):
        groups[bot.trait, bot.level].append(bot)
    order = sorted(groups)
    return [groups[g][i] for i in range(max(map(len, groups.values()), default=0)) for g in order
            if i < len(groups[g])]


def human_auc(ratings: Mapping[str, Mapping[str, float]]) -> dict[str, float]:
    """Per trait, the AUC of the raters' domain score for prompted high vs low bots of that domain."""
    from m2hri_edge.study.stats import auc

    by_level: dict[tuple[str, str], list[float]] = defaultdict(list)
    for tag, scores in ratings.items():
        trait, level = _parse_tag(tag, RATINGS)
        by_level[trait, level].append(scores[trait])
    return {t: auc(by_level[t, "high"], by_level[t, "low"]) for t in TRAITS
            if by_level[t, "high"] and by_level[t, "low"]}


class FeatureCache:
    """Features already computed, one JSON line per (judge, conversation), appended as they come.

    A slow judge's run can be stopped and resumed, or grown (``--limit 30`` then ``--limit 60``:
    the stratified order keeps the first 30), without judging any bot twice.
    """

    def __init__(self, path: Path | None) -> None:
        self._path = path
        self._known: dict[tuple[str, str], dict[str, float]] = {}
        self._torn = False
        if path is not None and path.is_file():
            text = path.read_text(encoding="utf-8")
            self._torn = bool(text) and not text.endswith("\n")
            for n, line in enumerate(text.splitlines(), 1):
                try:
                    row = json.loads(line)
                    self._known[row["judge"], row["conversation_id"]] = row["features"]
                except (json.JSONDecodeError, KeyError, TypeError):
                    # a run killed mid-write leaves at most its last line torn; judge that bot again
                    print(f"warning: {path}:{n}: unreadable cache line, ignored", file=sys.stderr)

    def get(self, judge: str, conversation_id: str) -> dict[str, float] | None:
        return self._known.get((judge, conversation_id))

    def put(self, judge: str, conversation_id: str, features: dict[str, float]) -> None:
        self._known[judge, conversation_id] = features
        if self._path is not None:
            with self._path.open("a", encoding="utf-8") as f:
                if self._torn:  # end the torn line, so this record starts a line of its own
                    f.write("\n")
                    self._torn = False
                f.write(
                    json.dumps({"judge": judge, "conversation_id": conversation_id, "features": features})
                    + "\n"
                )


def judge_features(bots: Sequence[RatedBot], judge: TraitJudge, *, progress: bool = True,
                   cache: FeatureCache | None = None) -> tuple[list[dict[str, float] | None], int]:
    """Each bot's features by ``judge`` (None where the judge failed), and the failure count."""
    from tqdm import tqdm

    from m2hri_edge.backends.base import BackendError

    cache = cache or FeatureCache(None)
    out: list[dict[str, float] | None] = []
    failures = 0
    for bot in tqdm(bots, desc=judge.name, unit="bot", file=sys.stderr, disable=not progress):
        feats = cache.get(judge.name, bot.conversation_id)
        if feats is None:
            try:
                feats = judge.features(bot.lines)
            except BackendError as exc:
                failures += 1
                tqdm.write(f"{judge.name}: {bot.conversation_id}: {exc}", file=sys.stderr)
            else:
                cache.put(judge.name, bot.conversation_id, feats)
        out.append(feats)
    return out, failures


def agreement(
    bots: Sequence[RatedBot], feats: Sequence[Mapping[str, float] | None]
) -> dict[str, dict[str, Any]]:
    """Per trait: AUC of every feature for prompted high vs low bots of that domain (``feature_auc``),
    the trait score's AUC (``auc``), and its Spearman rho with the human domain score."""
    from m2hri_edge.study.stats import auc, spearman

    figures: dict[str, dict[str, Any]] = {}
    for trait in TRAITS:
        rows = [(b, f) for b, f in zip(bots, feats, strict=True) if f is not None]
        high = [f for b, f in rows if b.trait == trait and b.level == "high"]
        low = [f for b, f in rows if b.trait == trait and b.level == "low"]
        rated = [(b.human[trait], f[trait]) for b, f in rows if b.human is not None]
        entry: dict[str, Any] = {"n_high": len(high), "n_low": len(low), "n_rated": len(rated)}
        if high and low:
            entry["feature_auc"] = {
                k: round(auc([h[k] for h in high], [lo[k] for lo in low]), 3) for k in high[0]
            }
            entry["auc"] = entry["feature_auc"][trait]
        if len(rated) >= 3:
            rho = spearman([r[0] for r in rated], [r[1] for r in rated])
            entry["spearman_human"] = round(rho, 3)
        figures[trait] = entry
    return figures


def best_trait_scores(per_judge: Mapping[str, Mapping[str, Mapping[str, Any]]]) -> dict[str, tuple[str, str]]:
    """Per trait, the judge whose own trait score has the highest dev AUC (ties: the higher Spearman
    rho with the human rater): the preregistration rule."""
    best: dict[str, tuple[str, str]] = {}
    for trait in TRAITS:
        scored = [(figs[trait]["auc"], figs[trait].get("spearman_human", -1.0), name)
                  for name, figs in per_judge.items() if "auc" in figs[trait]]
        if scored:
            best[trait] = (max(scored)[2], trait)
    return best


def validate(bots: Sequence[RatedBot], judges: Iterable[TraitJudge], *, progress: bool = True,
             cache: FeatureCache | None = None) -> dict[str, Any]:
    """All judges' agreement figures, their time, each bot's trait scores, and the preregistration
    the dev data suggests. Timing counts only the bots judged in this run (not those from ``cache``)."""
    cache = cache or FeatureCache(None)
    per_judge: dict[str, dict[str, Any]] = {}
    timing: dict[str, dict[str, float]] = {}
    scores: dict[str, dict[str, dict[str, float] | None]] = {}
    for judge in judges:
        fresh = sum(cache.get(judge.name, b.conversation_id) is None for b in bots)
        start = time.perf_counter()
        feats, failures = judge_features(bots, judge, progress=progress, cache=cache)
        seconds = time.perf_counter() - start
        per_judge[judge.name] = agreement(bots, feats)
        timing[judge.name] = {"seconds": round(seconds, 2), "bots_judged": fresh,
                              "seconds_per_bot": round(seconds / max(fresh, 1), 3), "failures": failures}
        scores[judge.name] = {b.conversation_id: None if f is None else {t: f[t] for t in TRAITS}
                              for b, f in zip(bots, feats, strict=True)}
    suggested = best_trait_scores(per_judge)
    return {"bots": len(bots), "judges": per_judge, "timing": timing, "scores": scores,
            "suggested_preregistration": {t: list(v) for t, v in suggested.items()},
            "preregistered": {t: list(v) for t, v in PREREGISTERED.items()}}


def _table(figures: Mapping[str, Any], human: Mapping[str, float]) -> str:
    head = f"{'judge':12s}" + "".join(f"  {t}: AUC  rho " for t in TRAITS)
    rows = [
        head,
        f"{'human':12s}" + "".join(f"  {t}: {human.get(t, float('nan')):.2f}      " for t in TRAITS),
        f"{'(README)':12s}" + "".join(f"  {t}: {HUMAN_AUC_README[t]:.2f}      " for t in TRAITS),
    ]
    for name, per_trait in figures["judges"].items():
        cells = []
        for t in TRAITS:
            e = per_trait[t]
            cells.append(
                f"  {t}: {e.get('auc', float('nan')):.2f} {e.get('spearman_human', float('nan')):+.2f}"
            )
        rows.append(f"{name:12s}" + "".join(cells))
    return "\n".join(rows)


def register_eval(eval_subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Adds ``m2hri eval personality`` to the ``eval`` command group."""
    p = eval_subparsers.add_parser(
        "personality", help="validate the trait judges against prompted levels and human BFI-XS"
    )
    p.add_argument(
        "--data",
        type=Path,
        default=None,
        help=f"a folder holding {CONVERSATIONS} and {RATINGS} (the eval/personality layout)",
    )
    add_file_options(
        p,
        (
            (
                "--conversations",
                "conversations",
                "conversations, JSON: id -> turns with role and text, "
                "the system turn's purposeId DOMAIN_high|low_N",
            ),
            (
                "--ratings",
                "ratings",
                "human BFI-XS ratings, CSV with Tag, Level and the 15 items "
                "(optional: without them no human figures)",
            ),
        ),
    )
    p.add_argument(
        "--config",
        default="configs/twin-ci.toml",
        help="config naming the chat model (LLM judges) and the embedder (embedding judges)",
    )
    p.add_argument(
        "--judges",
        default=",".join(DEFAULT_JUDGES),
        help=f"comma-separated judges, of: {', '.join(JUDGE_NAMES)} "
        "(default: those needing no chat model, the lexicon and embedding judges)",
    )
    p.add_argument(
        "--limit", type=int, default=None, help="first N bots, cycling through domain/level (quick run)"
    )
    p.add_argument("--json", type=Path, default=None, help="write the figures as JSON here")
    p.add_argument(
        "--cache",
        type=Path,
        default=None,
        help="JSONL of judged bots: reused and appended, so an interrupted or larger run resumes",
    )
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.set_defaults(func=_main)


def _main(args: argparse.Namespace) -> int:
    names = [n.strip() for n in args.judges.split(",") if n.strip()]
    unknown = [n for n in names if n not in JUDGE_NAMES]
    if unknown or not names:
        print(
            f"error: --judges {args.judges!r}: unknown {', '.join(unknown) or '(none given)'}; "
            f"should be of: {', '.join(JUDGE_NAMES)}",
            file=sys.stderr,
        )
        return 2
    if args.limit is not None and args.limit < 1:
        print(f"error: --limit must be at least 1, got {args.limit}", file=sys.stderr)
        return 2
    try:
        paths, skipped = choose_inputs(
            args.data,
            {"conversations": args.conversations, "ratings": args.ratings},
            {"conversations": CONVERSATIONS, "ratings": RATINGS},
            {"conversations": "--conversations", "ratings": "--ratings"},
        )
        if "conversations" not in paths:
            raise DataError(f"needs the conversations: {CONVERSATIONS} in --data, or --conversations FILE")
        bots = read_rated_bots(paths["conversations"], paths.get("ratings"), args.limit)
        human = human_auc(load_human_ratings(paths["ratings"])) if "ratings" in paths else {}
    except DataFileError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for note in skipped:
        print(f"skipped {note}", file=sys.stderr)
    chat = embedder = None
    line_tokens = 1200
    if any(n in LLM_JUDGES or n in EMBED_JUDGES for n in names):
        from m2hri_edge.backends.factory import make_chat_backend, make_embedder
        from m2hri_edge.config import ConfigError, load_config

        try:
            cfg = load_config(args.config)
        except (ConfigError, FileNotFoundError) as exc:
            print(f"error: --config {args.config}: {exc}", file=sys.stderr)
            return 2
        if any(n in LLM_JUDGES for n in names):
            chat = make_chat_backend(cfg.llm)
            line_tokens = max(64, cfg.llm.n_ctx - _LLM_OVERHEAD_TOKENS)
        if any(n in EMBED_JUDGES for n in names):
            # another embedder is another judge: SPREAD was measured with all-MiniLM-L6-v2
            embedder = make_embedder(cfg.embed)
    print(f"judging {len(bots)} bots from {paths['conversations']} with {', '.join(names)}", file=sys.stderr)
    judges = [make_judge(n, chat=chat, line_tokens=line_tokens, embedder=embedder) for n in names]
    figures = validate(bots, judges, progress=not args.quiet, cache=FeatureCache(args.cache))
    figures["inputs"] = {k: str(v) for k, v in paths.items()}
    figures["human_auc"] = {t: round(v, 3) for t, v in human.items()}
    figures["human_auc_readme"] = HUMAN_AUC_README
    if chat is not None:
        figures["config"] = str(args.config)
    print(_table(figures, human))
    print(f"suggested preregistration (best dev AUC): {figures['suggested_preregistration']}")
    print(f"frozen PREREGISTERED: {figures['preregistered']}")
    if args.json:
        args.json.write_text(json.dumps(figures, indent=2) + "\n", encoding="utf-8")
    return 0
