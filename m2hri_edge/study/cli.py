"""``m2hri study run | report | show``: the paper's study blocks, run through the real loop and measured."""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

from m2hri_edge.cli import help_handler
from m2hri_edge.study.blocks import BLOCK_NAMES


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    study = subparsers.add_parser(
        "study", help="run the study blocks (personality, memory, coordination) and report"
    )
    sub = study.add_subparsers(dest="study_command", metavar="SUBCOMMAND")

    run = sub.add_parser("run", help="run a block's variations through the real loop")
    run.add_argument(
        "--block", required=True, help=f"one of: {', '.join(BLOCK_NAMES)}; or a block file (.yaml)"
    )
    run.add_argument(
        "--config", type=Path, default=Path("configs/twin-ci.toml"), help="TOML config (default: %(default)s)"
    )
    count = run.add_mutually_exclusive_group()
    count.add_argument(
        "--variations", type=int, default=None, help="how many user-script variations (default 20)"
    )
    count.add_argument("--limit", type=int, default=None, help="the same as --variations")
    run.add_argument("--model", default=None, help="override llm.model: a manifest name or a .gguf path")
    run.add_argument("--seed", type=int, default=0, help="seed of the variations (default: %(default)s)")
    run.add_argument(
        "--out", type=Path, default=Path("runs/study"), help="run folders go here (default: %(default)s)"
    )
    run.add_argument("--resume", action="store_true", help="keep finished runs, redo unfinished ones")
    run.add_argument("--video", action="store_true", help="also render each session's twin video")
    run.add_argument(
        "--executor",
        choices=["recording", "twin", "bridge"],
        default=None,
        help="override execution.executor (recording skips the bridge; the twin still validates)",
    )
    run.add_argument("--condition", action="append", default=None,
                     help="run only this condition (repeatable; default: all of the block's)")
    run.add_argument(
        "--turns", type=int, default=None, help="cut every session to its first N turns (smoke runs)"
    )
    run.set_defaults(func=_run)

    report = sub.add_parser("report", help="measure the finished runs; write Markdown and PNG figures")
    report.add_argument("--runs", type=Path, default=Path("runs/study"), help="(default: %(default)s)")
    report.add_argument("--out", type=Path, default=Path("report"), help="(default: %(default)s)")
    report.add_argument("--judge", action="append", default=None, metavar="TRAIT=JUDGE",
                        help="read a trait (O, C, E, A, N) with another judge's trait score instead of its "
                             "preregistered feature, e.g. O=style; repeatable. The report marks it")
    report.set_defaults(func=_report)

    show = sub.add_parser("show", help="print a block's variations (the user scripts and what is expected)")
    show.add_argument(
        "--block", required=True, help=f"one of: {', '.join(BLOCK_NAMES)}; or a block file (.yaml)"
    )
    show.add_argument("--variations", type=int, default=2)
    show.add_argument("--seed", type=int, default=0)
    show.set_defaults(func=_show)
    study.set_defaults(func=help_handler(study))


def _positive(value: int | None, flag: str) -> None:
    if value is not None and value < 1:
        raise ValueError(f"{flag}: expected a positive number, got {value}")


def _run(args: argparse.Namespace) -> int:
    from m2hri_edge.config import ConfigError
    from m2hri_edge.study.blocks import BlockError, load_block
    from m2hri_edge.study.runner import RunOptions, StudyRunError, run_block

    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    n = args.variations or args.limit or 20
    try:
        _positive(n, "--variations")
        _positive(args.turns, "--turns")
        block = load_block(args.block)
        opts = RunOptions(
            args.config,
            args.out,
            n,
            args.seed,
            args.resume,
            args.video,
            args.executor,
            args.turns,
            tuple(args.condition or ()),
            args.model,
        )
        folders = run_block(block, opts, progress=lambda line: print(line, file=sys.stderr))
    except (BlockError, ConfigError, StudyRunError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"{len(folders)} runs under {args.out / block.name}")
    return 0


def _report(args: argparse.Namespace) -> int:
    from m2hri_edge.study.report import write_report
    from m2hri_edge.study.runner import StudyRunError

    judge_of = {}
    for item in args.judge or ():
        letter, sep, name = item.partition("=")
        if not sep or not letter.strip() or not name.strip():
            print(f"error: --judge {item!r}: should be TRAIT=JUDGE, e.g. O=style", file=sys.stderr)
            return 2
        judge_of[letter.strip().upper()] = name.strip()
    try:
        path = write_report(args.runs, args.out, judge_of=judge_of)
    except (FileNotFoundError, StudyRunError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {path}")
    return 0


def _show(args: argparse.Namespace) -> int:
    from m2hri_edge.study.blocks import BlockError, load_block

    try:
        block = load_block(args.block)
    except BlockError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    for v in block.variations(args.variations, args.seed):
        print(json.dumps(v.to_dict(), indent=2, ensure_ascii=False))
    return 0
