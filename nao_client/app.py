"""Builds a nao_client server from the app config and runs it until SIGTERM/SIGINT.

``python -m nao_client --config configs/nao-lab.toml`` serves every robot of the config (or the
ids given by ``bridge.robots`` / ``--robots``) with the adapter named in ``bridge.adapter``.
Start-up refuses unsafe settings (see :mod:`m2hri_wire.security`) with exit status 2.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import signal
import sys
import threading
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from m2hri_wire.keys import KeyFileError, load_approval_key
from m2hri_wire.protocol import READY_PREFIX
from m2hri_wire.security import SecurityError
from m2hri_wire.settings import ConfigError, RobotSideConfig, load_robot_side, robot_side_from_dict
from nao_client.adapters.base import AdapterError, RobotAdapter
from nao_client.guard import Guard, GuardError
from nao_client.options import add_arguments
from nao_client.server import NaoClientServer, ServerSettings
from twin.library import check_posture

log = logging.getLogger("nao_client")


def served_robots(cfg: RobotSideConfig, only: Sequence[str] = ()) -> list[str]:
    """The robot ids this process serves; unknown ids are a config error."""
    known = [a.robot_id for a in cfg.agents]
    chosen = list(only or cfg.bridge.robots or known)
    unknown = [r for r in chosen if r not in known]
    if unknown:
        raise ConfigError(
            f"{cfg.source}: bridge.robots: unknown robot {unknown[0]!r}; robots are {', '.join(known)}"
        )
    return chosen


def build_adapters(
    cfg: RobotSideConfig,
    robots: Sequence[str],
    kind: str,
    guard: Guard,
    record_path: str | None = None,
    durations_s: dict[str, float] | None = None,
) -> dict[str, RobotAdapter]:
    """One adapter per robot: "qi" (real NAOs at each agent's ``address``), "twin" or "recording"."""
    adapters: dict[str, RobotAdapter] = {}
    try:
        for rid in robots:
            agent = next(a for a in cfg.agents if a.robot_id == rid)
            if kind == "qi":
                from nao_client.adapters.qi_adapter import QiAdapter

                if not agent.address:
                    raise ConfigError(
                        f"{cfg.source}: agents.{agent.name}.address: the NAOqi URL is needed for the qi "
                        "adapter"
                    )
                adapters[rid] = QiAdapter(
                    rid,
                    agent.address,
                    animated_speech=cfg.bridge.animated_speech,
                    timeout_s=cfg.bridge.naoqi_timeout_s,
                    # the default binds each robot's id (mypy cannot infer a lambda with defaults)
                    joint_state=lambda r=rid: guard.joints(r),  # type: ignore[misc]
                )
            elif kind == "twin":
                from nao_client.adapters.twin_adapter import TwinAdapter, TwinRoom

                room = TwinRoom.shared(cfg)
                adapters[rid] = TwinAdapter(rid, room)
            elif kind == "recording":
                from nao_client.adapters.recording import RecordingAdapter

                adapters[rid] = RecordingAdapter(rid, durations_s or {}, log_path=record_path)
            else:
                raise ConfigError(f"bridge.adapter: {kind!r} is not allowed; use 'qi', 'twin' or 'recording'")
    except Exception:
        for a in adapters.values():
            a.close()
        raise
    return adapters


def build_server(
    cfg: RobotSideConfig,
    *,
    robots: Sequence[str] = (),
    adapter: str | None = None,
    record_path: str | None = None,
    durations_s: dict[str, float] | None = None,
    **overrides: Any,
) -> NaoClientServer:
    """A ready (bound, not yet serving) server for ``cfg``."""
    chosen = served_robots(cfg, robots)
    guard = Guard.from_config(cfg, chosen, load_approval_key(cfg.bridge.keys_dir))
    adapters = build_adapters(cfg, chosen, adapter or cfg.bridge.adapter, guard, record_path, durations_s)
    try:
        return NaoClientServer(ServerSettings.from_config(cfg.bridge, **overrides), adapters, guard)
    except Exception:
        for a in adapters.values():
            a.close()
        guard.close()
        raise


def _load(args: argparse.Namespace) -> RobotSideConfig:
    if args.config_json:
        data = json.loads(Path(args.config_json).read_text(encoding="utf-8"))
        cfg = robot_side_from_dict(data, args.config_json)
    else:
        cfg = load_robot_side(args.config)
    problem = check_posture(cfg.twin.initial_posture)
    if problem:
        raise ConfigError(f"{cfg.source}: {problem}")
    return cfg


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m nao_client``: serve until SIGTERM or SIGINT; exit 2 on a refused start-up."""
    parser = argparse.ArgumentParser(prog="nao_client", description="Runs approved actions on the NAOs.")
    add_arguments(parser)
    return run(parser.parse_args(argv))


def run(args: argparse.Namespace) -> int:
    """Serves with parsed :func:`add_arguments` options; never returns normally once serving."""
    logging.basicConfig(
        level=logging.INFO if args.verbose else logging.WARNING,
        format="%(asctime)s nao_client %(levelname)s %(message)s",
        stream=sys.stderr,
    )
    if args.parent_pid and not follows_parent(args.parent_pid, args.parent_death_signal):
        return 1
    try:
        cfg = _load(args)
        bridge_changes: dict[str, Any] = {}
        if args.insecure:
            bridge_changes["insecure"] = True
        if args.bind:
            bridge_changes["bind"] = args.bind
        if args.state_dir:
            bridge_changes["state_dir"] = args.state_dir
        if bridge_changes:
            cfg = cfg.with_overrides(bridge=bridge_changes)
        durations = {}
        for item in args.duration:
            name, _, seconds = item.partition("=")
            durations[name] = float(seconds)
        robots = [r for r in args.robots.split(",") if r]
        server = build_server(
            cfg, robots=robots, adapter=args.adapter, record_path=args.record, durations_s=durations
        )
    except (ConfigError, SecurityError, KeyFileError, GuardError, AdapterError, OSError, ValueError) as exc:
        print(f"nao_client: {exc}", file=sys.stderr)
        return 2

    def on_signal(signum: int, frame: Any) -> None:
        server.request_shutdown()

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    print(f"{READY_PREFIX}{server.endpoint} robots={','.join(sorted(server.adapters))}", flush=True)
    serve = threading.Thread(target=server.serve, name="nao-client-loop", daemon=True)
    serve.start()
    if args.parent_pid:
        threading.Thread(
            target=_watch_parent, args=(args.parent_pid, server, serve), name="nao-client-parent", daemon=True
        ).start()
    while serve.is_alive():
        serve.join(0.1)  # the main thread must stay free to run the signal handler
    # closing a NAOqi session can hang on a dead link: give it half a second, motion is already stopped
    closer = threading.Thread(target=_close_all, args=(server,), daemon=True)
    closer.start()
    closer.join(0.5)
    sys.stdout.flush()
    sys.stderr.flush()
    # native threads (libqi, PyBullet) may keep the interpreter from exiting; motion is stopped, so leave now
    os._exit(0)


def follows_parent(parent_pid: int, death_signal: bool) -> bool:
    """Asks Linux for SIGTERM when the parent dies; False when it is already gone."""
    if death_signal and sys.platform.startswith("linux"):
        import ctypes

        pr_set_pdeathsig = 1
        try:
            ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, signal.SIGTERM, 0, 0, 0)
        except (OSError, AttributeError):
            pass  # the watcher thread still notices the parent's end
    return os.getppid() == parent_pid


def _watch_parent(
    parent_pid: int, server: NaoClientServer, serving: threading.Thread, period_s: float = 0.2
) -> None:
    """A nao_client started by a run must not outlive it, even when the run was SIGKILLed."""
    while serving.is_alive():
        serving.join(period_s)
        if os.getppid() != parent_pid:
            log.warning("the process that started nao_client (pid %d) is gone; stopping", parent_pid)
            server.request_shutdown()
            return


def _close_all(server: NaoClientServer) -> None:
    for a in server.adapters.values():
        try:
            a.close()
        except Exception:  # closing is best effort
            log.exception("closing the adapter of %s failed", a.robot_id)
    server.guard.close()
