"""``m2hri eval replies TRANSCRIPT...``: the reply checker's rates and flagged lines, and its precision/recall
on a labelled set (``--labels``). The checks themselves are documented in
:mod:`m2hri_edge.study.reply_checks`.

Example:
    m2hri eval replies runs/20261221-004015/transcript.jsonl --json figures.json
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Iterable, Sequence
from pathlib import Path
from typing import Any

from m2hri_edge.datafiles import numbered_jsonl
from m2hri_edge.study.dialogue import CheckResult, Dialogue, Finding, TranscriptError, load_dialogue
from m2hri_edge.study.reply_checks import CHECKS, RUNNERS


def check_dialogues(dialogues: Iterable[Dialogue], checks: Sequence[str] = CHECKS) -> dict[str, CheckResult]:
    """Every check over every dialogue, merged per check."""
    merged: dict[str, list[CheckResult]] = {c: [] for c in checks}
    for dialogue in dialogues:
        for check in checks:
            merged[check].append(RUNNERS[check](dialogue))
    return {c: CheckResult(c, sum(r.checked for r in rs), tuple(f for r in rs for f in r.findings))
            for c, rs in merged.items()}


def rates(results: dict[str, CheckResult]) -> dict[str, dict[str, Any]]:
    """Per check: checked, flagged, rate (None when nothing was checked) and the flagged lines."""
    return {c: {"checked": r.checked, "flagged": len(r.findings),
                "rate": round(len(r.findings) / r.checked, 4) if r.checked else None,
                "lines": [_finding_dict(f) for f in r.findings]} for c, r in results.items()}


def _finding_dict(f: Finding) -> dict[str, Any]:
    return {"file": f.line.file, "turn": f.line.turn, "agent": f.line.agent, "speech": f.line.speech,
            "reason": f.reason}


# ---------------------------------------------------------------- labelled set
def load_labels(path: Path) -> list[dict[str, Any]]:
    """Labels: one JSON object a line, ``{"file", "turn", "agent", "speech", "fire": [checks]}``.

    Raises:
        TranscriptError: missing file, a line that is not JSON, or an unknown check name.
    """
    labels = []
    for number, item in numbered_jsonl(path, "labelled line", error=TranscriptError):
        unknown = set(item.get("fire", [])) - set(CHECKS)
        if not {"file", "turn", "agent"} <= set(item) or unknown:
            raise TranscriptError(f"{path}: line {number}: needs file, turn, agent and fire of "
                                  f"{', '.join(CHECKS)}"
                                  + (f"; unknown {', '.join(sorted(unknown))}" if unknown else ""))
        labels.append(item)
    return labels


def score(results: dict[str, CheckResult], labels: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    """Precision and recall of each check against the labelled
    lines (flags on unlabelled lines are ignored)."""
    labelled = {(x["file"], int(x["turn"]), x["agent"]): set(x.get("fire", [])) for x in labels}
    out = {}
    for check, result in results.items():
        flagged = {f.line.key for f in result.findings} & labelled.keys()
        truth = {k for k, fire in labelled.items() if check in fire}
        tp = len(flagged & truth)
        out[check] = {"labelled_positive": len(truth), "flagged": len(flagged), "true_positive": tp,
                      "precision": round(tp / len(flagged), 4) if flagged else None,
                      "recall": round(tp / len(truth), 4) if truth else None,
                      "false_alarms": sorted(flagged - truth), "missed": sorted(truth - flagged)}
    return out


# ---------------------------------------------------------------- command line
def register_eval(eval_subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Adds ``m2hri eval replies`` to the ``eval`` command group."""
    p = eval_subparsers.add_parser(
        "replies", help="check the robots' replies in transcripts as a listener would"
    )
    p.add_argument("transcripts", nargs="+", type=Path, metavar="TRANSCRIPT", help="transcript.jsonl files")
    p.add_argument(
        "--json", type=Path, default=None, help="write the rates and flagged lines as JSON here ('-': stdout)"
    )
    p.add_argument(
        "--labels",
        type=Path,
        default=None,
        help="a labelled set (JSONL of file, turn, agent, fire): also report each check's precision/recall",
    )
    p.add_argument("--show", type=int, default=5, help="flagged lines printed per check (default 5)")
    p.set_defaults(func=_main)


def _main(args: argparse.Namespace) -> int:
    try:
        dialogues = [load_dialogue(path) for path in args.transcripts]
        labels = load_labels(args.labels) if args.labels else None
    except TranscriptError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    results = check_dialogues(dialogues)
    figures: dict[str, Any] = {"transcripts": [str(p) for p in args.transcripts],
                               "robot_lines": sum(len(d.lines) for d in dialogues), "checks": rates(results)}
    if labels is not None:
        figures["labelled"] = {"lines": len(labels), "scores": score(results, labels)}
    _print_text(figures, args.show)
    if args.json is not None:
        text = json.dumps(figures, indent=2, ensure_ascii=False)
        if str(args.json) == "-":
            print(text)
        else:
            args.json.write_text(text + "\n", encoding="utf-8")
    return 0


def _print_text(figures: dict[str, Any], show: int) -> None:
    out = sys.stdout
    print(f"{figures['robot_lines']} robot lines in {len(figures['transcripts'])} transcript(s)", file=out)
    scores = figures.get("labelled", {}).get("scores", {})
    for check, fig in figures["checks"].items():
        rate = "n/a" if fig["rate"] is None else f"{fig['rate']:.1%}"
        extra = ""
        if check in scores:
            s = scores[check]
            extra = (
                f"   precision {_pct(s['precision'])} recall {_pct(s['recall'])} "
                f"({s['labelled_positive']} labelled)"
            )
        print(f"{check:20s} {fig['flagged']:4d}/{fig['checked']:<4d} {rate:>6s}{extra}", file=out)
        for line in fig["lines"][:max(show, 0)]:
            print(
                f"    {line['file']} turn {line['turn']} "
                f"{line['agent']}: {line['speech']!r} -- {line['reason']}",
                file=out,
            )


def _pct(value: float | None) -> str:
    return "n/a" if value is None else f"{value:.0%}"
