"""The ``m2hri`` command line.

Core commands (run, replay) live here; each stage adds its own subcommands through a
``register(subparsers)`` function in its module, listed in ``_STAGE_COMMANDS``. Those modules import
their heavy libraries inside the handlers, so ``m2hri --help`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from m2hri_edge.cpu_features import CpuMismatchError

# module -> provides register(subparsers); each handler returns a process exit code
_STAGE_COMMANDS = (
    "m2hri_edge.models.cli",  # models list | install | verify
    "m2hri_edge.cpu_features",  # doctor
    "m2hri_edge.session_cli",  # run, replay
    "m2hri_edge.eval_cli",  # eval coordination | memory | personality | replies
    "m2hri_edge.train_cli",  # train addressee
    "m2hri_edge.bench",  # bench loop
    "m2hri_edge.memory.cli",  # memory show | search | export | forget
    "m2hri_edge.perception.cli",  # transcribe
    "m2hri_edge.bridge.cli",  # keys generate | authorize, bridge serve
    "twin.cli",  # twin check | show | render
    "m2hri_edge.study.cli",  # study run | report | show
    "m2hri_edge.console.cli",  # console (the operator's web page)
)


# commands whose module is known without importing every stage: a run's bad config is reported at once
_COMMAND_MODULE = {"run": "m2hri_edge.session_cli", "replay": "m2hri_edge.session_cli"}


def build_parser(modules: Sequence[str] = _STAGE_COMMANDS) -> argparse.ArgumentParser:
    """The argument parser with the subcommands of ``modules`` (default: every stage's)."""
    parser = argparse.ArgumentParser(
        prog="m2hri",
        description="Offline two-robot conversations with personality, memory and coordination.",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for module_name in modules:
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            # a stage that is not part of this checkout yet; any other import failure is a bug
            if exc.name != module_name:
                raise
            continue
        module.register(subparsers)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``m2hri`` command."""
    argv = list(sys.argv[1:] if argv is None else argv)
    known = _COMMAND_MODULE.get(argv[0]) if argv else None
    parser = build_parser((known,) if known else _STAGE_COMMANDS)
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except CpuMismatchError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
