"""The ``m2hri`` command line.

Core commands (run, replay) live here; each stage adds its own subcommands through a
``register(subparsers)`` function in its module, listed in ``_STAGE_COMMANDS``. Those modules import
their heavy libraries inside the handlers, so ``m2hri --help`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from m2hri_edge.cpu_features import CpuMismatchError

# module -> provides register(subparsers); each handler returns a process exit code
_STAGE_COMMANDS = (
    "m2hri_edge.models.cli",  # models list | install | verify
    "m2hri_edge.cpu_features",  # doctor
    "m2hri_edge.session_cli",  # run, replay
    "m2hri_edge.evaluation.cli",  # eval coordination | memory | personality | replies
    "m2hri_edge.train_cli",  # train addressee
    "m2hri_edge.evaluation.bench",  # bench loop
    "m2hri_edge.memory.cli",  # memory show | search | export | forget
    "m2hri_edge.perception.cli",  # transcribe
    "m2hri_edge.bridge.cli",  # keys generate | authorize, bridge serve
    "twin.cli",  # twin check | show | render
    "m2hri_edge.study.cli",  # study run | report | show
    "m2hri_edge.console.cli",  # console (the operator's web page)
)


# commands whose module is known without importing every stage: a run's bad config is reported at once
_COMMAND_MODULE = {"run": "m2hri_edge.session_cli", "replay": "m2hri_edge.session_cli"}

# top-level package of an optional dependency -> the pyproject extra that installs it
_EXTRA_OF = {
    "llama_cpp": "llm",
    "sentence_transformers": "embed",
    "faiss": "embed",
    "torch": "embed",
    "pybullet": "twin",
    "qibullet": "twin",
    "zmq": "bridge",
    "qi": "nao",
    "faster_whisper": "asr",
    "sounddevice": "asr",
    "threadpoolctl": "asr",
    "cv2": "vision",
    "PIL": "vision",
    "skimage": "vision",
    "transformers": "vlm",
    "mediapipe": "pose",
    "nltk": "memory",
    "chromadb": "chroma",
    "matplotlib": "study",
    "vaderSentiment": "study",
    "empath": "study",
    "nrclex": "study",
    "scipy": "study",
    "selenium": "console",
    "uvicorn": "server",
    "fastapi": "server",
}
_OWN_PACKAGES = ("m2hri_edge", "twin", "nao_client")


def print_json(report: Any, path: Path | None) -> None:
    """A command's figures: as JSON on stdout, and into ``path`` (its folder made) when one is given."""
    text = json.dumps(report, indent=2)
    print(text)
    if path is not None:
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text + "\n", encoding="utf-8")


def help_handler(parser: argparse.ArgumentParser) -> Callable[[argparse.Namespace], int]:
    """The handler of a command group run without a subcommand: prints the group's help, exit code 2."""

    def show(args: argparse.Namespace) -> int:
        parser.print_help()
        return 2

    return show


class StageImportError(RuntimeError):
    """A stage's command module (or a package it needs) could not be imported."""


def missing_package(exc: ModuleNotFoundError, needed_by: str) -> str:
    """The message for a missing package: which one, who needs it, and the extra that installs it."""
    package = (exc.name or "").partition(".")[0] or str(exc)
    extra = _EXTRA_OF.get(package)
    if extra is not None:
        return (
            f"{needed_by} needs the optional package {package!r}: install the {extra!r} extra "
            f"(pip install 'm2hri-edge[{extra}]', or scripts/setup.sh)"
        )
    if package in _OWN_PACKAGES:
        return f"{needed_by} could not import {exc.name!r}: this installation of m2hri-edge is incomplete"
    return f"{needed_by} needs the package {package!r}, which is not installed"


def build_parser(modules: Sequence[str] | None = None) -> argparse.ArgumentParser:
    """The argument parser with the subcommands of ``modules`` (default: every stage's).

    Raises:
        StageImportError: a stage module could not be imported; the message names it and what is missing.
    """
    parser = argparse.ArgumentParser(
        prog="m2hri",
        description="Offline two-robot conversations with personality, memory and coordination.",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module_name in _STAGE_COMMANDS if modules is None else modules:
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            raise StageImportError(missing_package(exc, f"the command module {module_name}")) from exc
        module.register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``m2hri`` command."""
    argv = list(sys.argv[1:] if argv is None else argv)
    known = _COMMAND_MODULE.get(argv[0]) if argv else None
    try:
        parser = build_parser((known,) if known else None)
    except StageImportError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except CpuMismatchError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except ModuleNotFoundError as exc:
        if (exc.name or "").partition(".")[0] in _OWN_PACKAGES:
            raise  # a module of this project missing at run time is a bug, shown with its traceback
        print(f"error: {missing_package(exc, f'm2hri {args.command}')}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
