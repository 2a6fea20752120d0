"""``m2hri keys generate | authorize`` and ``m2hri bridge serve | status | stop | bench``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path
from typing import Any


def register(subparsers: Any) -> None:
    """Adds the ``keys`` and ``bridge`` commands."""
    keys = subparsers.add_parser("keys", help="bridge keys: generate, authorize")
    ksub = keys.add_subparsers(dest="keys_command", metavar="ACTION")
    gen = ksub.add_parser(
        "generate",
        help="write CURVE key pairs (secret files 0600) and the twin approval key",
        description="Without --name: the controller and nao_client key pairs named in the config, the "
        "approval key, and the controller authorized in the local allow-list (one machine, twin-only "
        "mode). With --name: just that key pair (e.g. on the lab machine: --name nao_client).",
    )
    gen.add_argument("--config", help="app config (keys_dir, key names); default: built-in defaults")
    gen.add_argument("--dir", help="keys folder (default: bridge.keys_dir)")
    gen.add_argument("--name", help="generate only this key pair")
    gen.add_argument("--approval", action="store_true", help="generate only the twin approval key")
    gen.add_argument("--force", action="store_true", help="replace existing keys")
    gen.set_defaults(func=_generate)
    auth = ksub.add_parser("authorize", help="allow a controller's public key on this nao_client")
    auth.add_argument("public_key", help="the controller's NAME.key file")
    auth.add_argument("--config", help="app config (bridge.allow_dir / keys_dir)")
    auth.add_argument("--allow-dir", help="allow-list folder (default: <keys_dir>/authorized)")
    auth.add_argument("--name", help="name for the entry (default: from the file name)")
    auth.set_defaults(func=_authorize)
    keys.set_defaults(func=lambda a: (keys.print_help(), 2)[1])

    bridge = subparsers.add_parser("bridge", help="nao_client server, link status, emergency stop, benchmark")
    bsub = bridge.add_subparsers(dest="bridge_command", metavar="ACTION")
    # every argument goes to nao_client unparsed (its --help too): the controller never imports nao_client
    serve = bsub.add_parser(
        "serve", help="run nao_client (same as python -m nao_client)", add_help=False, prefix_chars="\0"
    )
    serve.add_argument("nao_client_args", nargs=argparse.REMAINDER)
    serve.set_defaults(func=_serve)
    status = bsub.add_parser("status", help="check that nao_client answers, and the clock offset")
    status.add_argument("--config", required=True)
    status.add_argument("--timeout-s", type=float, default=5.0)
    status.set_defaults(func=_status)
    stop = bsub.add_parser("stop", help="emergency stop: halt every robot of every nao_client")
    stop.add_argument("--config", required=True)
    stop.set_defaults(func=_stop)
    bench = bsub.add_parser("bench", help="round-trip latency and throughput on loopback (CURVE on and off)")
    bench.add_argument("--n", type=int, default=2000, help="round trips per mode")
    bench.add_argument("--throughput-n", type=int, default=5000, help="commands in the throughput run")
    bench.set_defaults(func=_bench)
    bridge.set_defaults(func=lambda a: (bridge.print_help(), 2)[1])


def _config(path: str | None) -> Any:
    from m2hri_edge.config import AgentConfig, AppConfig, Personality, load_config

    if path:
        return load_config(path)
    neutral = Personality(3, 3, 3, 3, 3)
    return AppConfig(agents=(AgentConfig("default", neutral, "nao"),))


def _generate(args: argparse.Namespace) -> int:
    from m2hri_wire import keys
    from m2hri_wire.security import KeySettings

    cfg = _config(args.config)
    settings = KeySettings.from_config(cfg.bridge)
    folder = args.dir or settings.keys_dir
    try:
        if args.approval:
            path = keys.write_approval_key(folder, force=args.force)
            print(f"approval key {path} (0600; copy it to nao_client's keys folder over a private channel)")
            return 0
        if args.name:
            pub, sec = keys.generate(folder, args.name, force=args.force)
            print(
                f"public key {pub} (share it)\nsecret key {sec} (mode 0600, never copy it off this machine)"
            )
            return 0
        for name in (settings.client_key, settings.server_key):
            pub, sec = keys.generate(folder, name, force=args.force)
            print(f"{name}: public {pub}, secret {sec} (0600)")
        allow = Path(args.dir) / "authorized" if args.dir else settings.allow_path
        dst = keys.authorize(keys.public_path(folder, settings.client_key), allow)
        print(f"authorized {settings.client_key} for this machine's nao_client: {dst}")
        approval = keys.write_approval_key(folder, force=args.force)
        print(f"approval key {approval} (0600; the twin gate and nao_client share it)")
    except keys.KeyFileError as exc:
        print(f"m2hri keys generate: {exc}", file=sys.stderr)
        return 2
    return 0


def _authorize(args: argparse.Namespace) -> int:
    from m2hri_wire import keys
    from m2hri_wire.security import KeySettings

    cfg = _config(args.config)
    allow = args.allow_dir or KeySettings.from_config(cfg.bridge).allow_path
    try:
        dst = keys.authorize(args.public_key, allow, name=args.name)
    except keys.KeyFileError as exc:
        print(f"m2hri keys authorize: {exc}", file=sys.stderr)
        return 2
    print(f"authorized {args.public_key} -> {dst}; restart nao_client to load it")
    return 0


def _serve(args: argparse.Namespace) -> int:
    """Becomes ``python -m nao_client ARGS`` (same process: signals and the exit status are nao_client's)."""
    import os

    from m2hri_edge.bridge.local import nao_client_command, nao_client_env

    cmd = nao_client_command(*args.nao_client_args)
    sys.stdout.flush()
    sys.stderr.flush()
    os.execve(cmd[0], cmd, nao_client_env())
    return 1  # not reached: execve replaces this process or raises OSError


def _status(args: argparse.Namespace) -> int:
    import time

    from m2hri_edge.bridge.client import BridgeClient, BridgeError
    from m2hri_wire.protocol import message
    from m2hri_wire.security import KeySettings, SecurityError

    cfg = _config(args.config)
    b = cfg.bridge
    endpoints = sorted({b.endpoints.get(a.robot_id, b.endpoint) for a in cfg.agents})
    worst = 0
    for endpoint in endpoints:
        try:
            with BridgeClient(
                endpoint,
                KeySettings.from_config(b),
                timeout_ms=b.timeout_ms,
                retries=b.retries,
                heartbeat_ms=b.heartbeat_ms,
            ) as client:
                sent = time.time()
                reply = client.request(message("heartbeat"), ("heartbeat",), args.timeout_s)
                rtt = time.time() - sent
                offset = float(reply.body.get("server_time", sent)) - (sent + rtt / 2)
                print(
                    f"{endpoint}: nao_client answers; round trip {rtt * 1000:.1f} ms, "
                    f"its clock is {offset * 1000:+.1f} ms from ours"
                )
                if abs(offset) * 1000 > b.max_clock_skew_ms / 2:
                    print("  WARNING: clocks differ by more than half of bridge.max_clock_skew_ms; run NTP")
                    worst = max(worst, 1)
        except (BridgeError, SecurityError) as exc:
            print(f"{endpoint}: NOT reachable: {exc}")
            worst = 1
    return worst


def _stop(args: argparse.Namespace) -> int:
    from m2hri_edge.bridge.executor import BridgeExecutor

    executor = BridgeExecutor(_config(args.config))
    try:
        executor.stop()
    finally:
        executor.close()
    return 0


def _bench(args: argparse.Namespace) -> int:
    from m2hri_edge.evaluation.bridge import run_bench

    print(run_bench(args.n, args.throughput_n))
    return 0
