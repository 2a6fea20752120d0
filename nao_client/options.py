"""nao_client's command-line options (``m2hri bridge serve`` hands its arguments to ``python -m
nao_client``)."""

from __future__ import annotations

import argparse


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """nao_client's options (``python -m nao_client``; ``m2hri bridge serve`` passes them through)."""
    src = parser.add_mutually_exclusive_group(required=True)
    src.add_argument("--config", help="the app config TOML (agents + [bridge])")
    src.add_argument("--config-json", help=argparse.SUPPRESS)  # how `m2hri run` hands over its config
    parser.add_argument(
        "--robots", default="", help="comma-separated robot ids to serve (default: bridge.robots)"
    )
    parser.add_argument("--adapter", choices=("qi", "twin", "recording"), help="overrides bridge.adapter")
    parser.add_argument("--bind", help="overrides bridge.bind (tcp://HOST:PORT; port 0 picks a free one)")
    parser.add_argument(
        "--insecure", action="store_true", help="plain ZMQ without CURVE: loopback tests only"
    )
    parser.add_argument("--record", help="recording adapter: append every call to this JSONL file")
    parser.add_argument(
        "--duration",
        action="append",
        default=[],
        metavar="ACTION=SECONDS",
        help="recording adapter: simulated duration of an action",
    )
    parser.add_argument("--state-dir", help="overrides bridge.state_dir (the command journal)")
    # set by `m2hri run` for the nao_client it starts: stop when that process is gone
    parser.add_argument("--parent-pid", type=int, default=0, help=argparse.SUPPRESS)
    parser.add_argument("--parent-death-signal", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("-v", "--verbose", action="store_true")
