"""``m2hri console``: start a session and serve the operator console next to it."""

from __future__ import annotations

import argparse
import logging
import os
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

from m2hri_edge.config import ConfigError, load_config

TOKEN_ENV = "M2HRI_CONSOLE_TOKEN"


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    """Adds the ``console`` command."""
    p = subparsers.add_parser("console", help="a local web page to watch, steer and stop a running session")
    p.add_argument("--config", default="configs/twin-ci.toml", help="TOML config (default: %(default)s)")
    p.add_argument(
        "--script", type=Path, default=None, help="a scenario YAML whose turns are queued at start"
    )
    p.add_argument("--paused", action="store_true", help="start paused: scripted turns wait for Resume")
    p.add_argument(
        "--host",
        default="127.0.0.1",
        help="address to bind (default: %(default)s); beyond loopback needs an operator token",
    )
    p.add_argument("--port", type=int, default=8765, help="port (default: %(default)s; 0 = any free port)")
    p.add_argument(
        "--token-file",
        type=Path,
        default=None,
        help=f"file holding the operator token (or set {TOKEN_ENV}); required beyond loopback",
    )
    p.add_argument(
        "--runs-dir", type=Path, default=None, help="where to write runs/<timestamp>/ (default from config)"
    )
    p.set_defaults(func=_console)


def read_token(path: Path | None) -> str | None:
    """The operator's token from ``path`` or the environment; None when neither gives one."""
    if path is not None:
        try:
            return path.read_text(encoding="utf-8").strip()
        except OSError as exc:
            raise ConfigError(f"--token-file {path}: cannot read it: {exc.strerror}") from None
    return os.environ.get(TOKEN_ENV) or None


def open_console(
    session: Any,
    *,
    host: str = "127.0.0.1",
    port: int = 0,
    token: str | None = None,
    study_config: Path | None = None,
    study_out: Path | None = None,
    components: Any = None,
    runs_dir: Path | None = None,
) -> tuple[Any, Any]:
    """Wraps a built session with the operator controls and serves them. Returns (server, operator).

    With ``study_config`` the page can also start study blocks (run with that config and ``components``,
    under ``study_out``). ``runs_dir``: where Forget this participant also redacts other transcripts.
    """
    from m2hri_edge.console.hub import EventHub
    from m2hri_edge.console.operator import Operator
    from m2hri_edge.console.server import ConsoleServer, check_token

    check_token(host, token)  # refuse a bad address or token before anything is wrapped
    hub = EventHub()
    study = None
    if study_config is not None:
        from m2hri_edge.console.study import StudyControl

        study = StudyControl(
            study_config, study_out or Path("runs/study"), hub.publish, components=components
        )
    operator = Operator(session, hub, runs_dir=runs_dir)
    try:
        server = ConsoleServer(operator, hub, host=host, port=port, token=token, study=study).start()
    except Exception:
        operator.close()
        raise
    return server, operator


def _console(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    from m2hri_edge.console.server import ConsoleError, check_token
    from m2hri_edge.session_cli import make_run_dir, open_runtime

    scenario = None
    try:
        token = read_token(args.token_file)
        check_token(args.host, token)
        if args.script:
            from m2hri_edge.scenario import load_scenario

            scenario = load_scenario(args.script)
        cfg = load_config(args.config, scenario.config_overrides if scenario else None)
        if scenario:
            scenario = load_scenario(args.script, {a.name for a in cfg.agents})
        from m2hri_edge.preflight import check_runtime

        check_runtime(cfg, runs_dir=args.runs_dir)  # before any model loads
    except (ConfigError, ConsoleError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    run_dir = make_run_dir(args.runs_dir or Path(cfg.session.runs_dir))
    print(f"loading models for {', '.join(a.name for a in cfg.agents)} ...", file=sys.stderr)
    from m2hri_edge.session import load_components

    components = load_components(cfg)
    session, cleanup = open_runtime(cfg, run_dir / "transcript.jsonl", echo=None, components=components)
    closers: list[Callable[[], None]] = [cleanup]
    try:
        try:
            server, operator = open_console(
                session,
                host=args.host,
                port=args.port,
                token=token,
                study_config=Path(args.config),
                study_out=run_dir / "study",
                components=components,
                runs_dir=run_dir.parent,
            )
        except OSError as exc:
            print(f"error: cannot serve on {args.host}:{args.port}: {exc.strerror}", file=sys.stderr)
            return 2
        closers[:0] = [server.close, operator.close]
        if args.paused:
            operator.pause("started with --paused")
        if scenario:
            operator.queue_script(scenario)
        shown = server.url if server.loopback else f"{server.url}?token=<operator token>"
        print(
            f"console: {shown}  (transcript: {run_dir / 'transcript.jsonl'}); Ctrl-C ends the session",
            file=sys.stderr,
        )
        threading.Event().wait()
    except KeyboardInterrupt:
        pass
    finally:
        for close in closers:
            close()
    return 0
