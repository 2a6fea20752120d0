"""Which of two speakers is higher on a trait, asked of the chat model: a pairwise LLM judge.

The study's recognition task is a comparison (which robot is the high one), and the preregistered
openness feature, the share of long words, misses robots that are plainly in character
(docs/BENCHMARKS.md, Study, session 12). This asks the chat model the comparison itself. Both
speakers' lines go into one prompt as "Speaker 1" and "Speaker 2"; the answer is the model's
next-token probability of "1" against "2". Each pair is asked in both orders and the two readings
averaged, so a preference for the first or the second position cancels:
``p(a higher) = (p1(a, b) + p2(b, a)) / 2``, and ``p(a higher) + p(b higher) = 1`` exactly.

It is measured here, not used: the study's verdicts stay with ``PREREGISTERED``. Two sources:

- ``--data``: ../shared/eval/personality, every pair of a prompted-high and a prompted-low bot of
  the trait's domain (``--limit`` pairs, in a fixed shuffled order): the dev validation;
- ``--runs``: a study run folder: for each run of the trait's block, the configured-high robot.

    .venv/bin/python scripts/pair_judge.py --trait O --data ../shared/eval/personality --limit 20 \\
        --runs runs/study-1.5b-s12-seed2 --model qwen2.5-coder-1.5b-instruct-q4_k_m
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import random
import sys
import time
from collections.abc import Sequence
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from m2hri_edge.backends.base import BackendError, ChatBackend, Message  # noqa: E402
from m2hri_edge.study.judges import fit_lines  # noqa: E402
from m2hri_edge.study.measures import TRAIT_LETTER, robot_lines, run_sessions  # noqa: E402
from m2hri_edge.study.runner import StudyRunError, load_runs  # noqa: E402

# the high pole of each trait, in the BFI-2-XS items' words (reverse-keyed items turned round)
HIGHER: dict[str, str] = {
    "O": "is more original, comes up with more new ideas, and is more interested in art and abstract ideas",
    "C": "is more organised, more reliable, and quicker to get started on tasks",
    "E": "is more talkative, more full of energy, and more of a leader",
    "A": "is kinder, more compassionate, and more polite to others",
    "N": "worries more, feels down more often, and is more easily upset",
}
_SYSTEM = ("You are a careful personality rater. You read what two speakers said and compare them. "
           "Judge only from how each speaker talks.")
BLOCK_OF = {letter: block for block, letter in TRAIT_LETTER.items()}


def pair_prompt(first: Sequence[str], second: Sequence[str], trait: str) -> list[Message]:
    """The messages for one order: ``first`` is Speaker 1."""
    if trait not in HIGHER:
        raise ValueError(f"unknown trait {trait!r}, should be one of: {', '.join(HIGHER)}")
    said = "\n\n".join(f"Speaker {n} said:\n" + "\n".join(f"- {line}" for line in lines)
                       for n, lines in ((1, first), (2, second)))
    return [Message("system", _SYSTEM),
            Message("user", f"{said}\n\nWhich speaker {HIGHER[trait]}? Answer with one digit: 1 or 2.")]


def first_speaker_share(chat: ChatBackend, first: Sequence[str], second: Sequence[str], trait: str) -> float:
    """p("1") / (p("1") + p("2")) for the model's first answer token."""
    result = chat.chat(pair_prompt(first, second, trait), max_tokens=1, temperature=0.0, top_logprobs=20)
    probs = {"1": 0.0, "2": 0.0}
    for token, logprob in result.first_token_logprobs.items():
        if token.strip() in probs:
            probs[token.strip()] += math.exp(logprob)
    total = probs["1"] + probs["2"]
    if total <= 0.0:
        raise BackendError(f"pair judge: neither 1 nor 2 among the model's likely first tokens: "
                           f"{sorted(result.first_token_logprobs)[:10]}")
    return probs["1"] / total


def prefer(chat: ChatBackend, a: Sequence[str], b: Sequence[str], trait: str, budget: int = 300) -> float:
    """How likely speaker ``a`` is the higher one on ``trait``, both orders averaged; each speaker's
    lines cut to about ``budget`` tokens."""
    if not a or not b:
        raise ValueError("pair judge: both speakers need at least one line")
    a, b = fit_lines(chat, a, budget), fit_lines(chat, b, budget)
    return (first_speaker_share(chat, a, b, trait) + 1.0 - first_speaker_share(chat, b, a, trait)) / 2.0


def dev_pairs(data: Path, trait: str, limit: int | None, seed: int = 0) -> list[tuple[str, list[str], list[str]]]:
    """(label, high bot's lines, low bot's lines) for the trait's prompted bots in ../shared/eval/personality."""
    from m2hri_edge.study.evaluation import load_rated_bots

    bots = [bot for bot in load_rated_bots(data) if bot.trait == trait]
    high = [bot for bot in bots if bot.level == "high"]
    low = [bot for bot in bots if bot.level == "low"]
    pairs = [(f"{h.tag} vs {lo.tag}", list(h.lines), list(lo.lines)) for h in high for lo in low]
    random.Random(seed).shuffle(pairs)
    return pairs[:limit] if limit else pairs


def run_pairs(runs: Path, trait: str, limit: int | None) -> list[tuple[str, list[str], list[str]]]:
    """(label, high robot's lines, low robot's lines) for each finished run of the trait's block."""
    pairs = []
    for run in load_runs(runs, [BLOCK_OF[trait]]):
        a, b = run["agents"]
        high = run["variation"]["expected"]["high"]
        low = b if high == a else a
        turns = run_sessions(run)[0]
        said_high, said_low = robot_lines(turns, high), robot_lines(turns, low)
        if said_high and said_low:
            pairs.append((f"{run['condition']}/{Path(run['folder']).name}", said_high, said_low))
    return pairs[:limit] if limit else pairs


def measure(chat: ChatBackend, pairs: Sequence[tuple[str, list[str], list[str]]], trait: str,
            budget: int) -> dict[str, object]:
    """Accuracy (the high one gets p > 0.5; exactly 0.5 counts half), mean p and seconds per pair."""
    ps, started = [], time.perf_counter()
    for n, (label, high, low) in enumerate(pairs, 1):
        ps.append(prefer(chat, high, low, trait, budget))
        print(f"  [{n}/{len(pairs)}] {label}: p(high) = {ps[-1]:.3f}", file=sys.stderr)
    elapsed = time.perf_counter() - started
    if not ps:
        return {"pairs": 0, "accuracy": None, "mean_p_high": None, "s_per_pair": None, "rows": []}
    correct = sum(1.0 if p > 0.5 else 0.5 if p == 0.5 else 0.0 for p in ps)  # scored unrounded
    return {"pairs": len(ps), "accuracy": round(correct / len(ps), 3), "mean_p_high": round(sum(ps) / len(ps), 3),
            "s_per_pair": round(elapsed / len(ps), 2),
            "rows": [{"pair": label, "p_high": round(p, 4)} for (label, _, _), p in zip(pairs, ps, strict=True)]}


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trait", required=True, choices=sorted(HIGHER))
    ap.add_argument("--data", type=Path, help="../shared/eval/personality: the dev bots")
    ap.add_argument("--runs", type=Path, help="a study run folder (m2hri study run --out)")
    ap.add_argument("--limit", type=int, default=None, help="at most this many pairs from each source")
    ap.add_argument("--config", type=Path, default=Path("configs/twin-ci.toml"))
    ap.add_argument("--model", default=None, help="override llm.model: a manifest name or a .gguf path")
    ap.add_argument("--line-tokens", type=int, default=300, help="each speaker's lines, cut to about this (default 300)")
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args(argv)
    if args.data is None and args.runs is None:
        ap.error("give --data, --runs or both")
    if args.limit is not None and args.limit < 1:
        ap.error(f"--limit must be at least 1, got {args.limit}")
    if args.data is not None and not args.data.is_dir():
        print(f"error: --data {args.data} is not a folder", file=sys.stderr)
        return 2
    if args.runs is not None and not args.runs.is_dir():
        print(f"error: --runs {args.runs} is not a folder", file=sys.stderr)
        return 2

    sources: dict[str, list[tuple[str, list[str], list[str]]]] = {}
    for name, source in (("dev", args.data), ("runs", args.runs)):
        if source is None:
            continue
        try:
            sources[name] = (dev_pairs(source, args.trait, args.limit) if name == "dev"
                             else run_pairs(source, args.trait, args.limit))
        except (ValueError, StudyRunError) as exc:  # eval/personality's DataError; a bad run record or transcript
            print(f"error: {exc}", file=sys.stderr)
            return 2
        if not sources[name]:
            print(f"error: no {args.trait} pairs under {source}", file=sys.stderr)
            return 2

    from m2hri_edge.backends.factory import make_chat_backend
    from m2hri_edge.config import ConfigError, load_config
    from m2hri_edge.model_manager import ModelError

    try:
        cfg = load_config(args.config)
        llm = dataclasses.replace(cfg.llm, model=args.model) if args.model else cfg.llm
        chat = make_chat_backend(llm)
    except (ConfigError, ModelError, FileNotFoundError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    out: dict[str, object] = {"trait": args.trait, "model": llm.model, "line_tokens": args.line_tokens}
    for name, pairs in sources.items():
        print(f"{name}: {len(pairs)} pairs", file=sys.stderr)
        figures = measure(chat, pairs, args.trait, args.line_tokens)
        out[name] = figures
        print(f"{name}: accuracy {figures['accuracy']} over {figures['pairs']} pairs, mean p(high) "
              f"{figures['mean_p_high']}, {figures['s_per_pair']} s per pair")
    if args.json:
        args.json.write_text(json.dumps(out, indent=2), encoding="utf-8")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
