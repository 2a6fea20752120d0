"""``m2hri run`` (interactive or scripted conversations) and ``m2hri replay`` (read a transcript)."""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

from m2hri_edge.config import AppConfig, ConfigError, load_config
from m2hri_edge.cpu_features import CpuMismatchError

if TYPE_CHECKING:
    from m2hri_edge.execution.base import Executor
    from m2hri_edge.execution.twin import TwinGate
    from m2hri_edge.scenario import Scenario
    from m2hri_edge.session import Components, Session


def register(subparsers: argparse._SubParsersAction[argparse.ArgumentParser]) -> None:
    run = subparsers.add_parser("run", help="talk with the robots (interactive, or a scripted scenario)")
    run.add_argument("--config", default="configs/twin-ci.toml", help="TOML config (default: %(default)s)")
    run.add_argument(
        "--script", type=Path, default=None, help="a scenario YAML file to run instead of typing"
    )
    run.add_argument(
        "--runs-dir", type=Path, default=None, help="where to write runs/<timestamp>/ (default from config)"
    )
    run.add_argument(
        "--coordination", choices=["calibrated", "none"], default=None, help="override session.coordination"
    )
    run.add_argument("--memory", choices=["on", "off"], default=None, help="override memory.long_term")
    run.add_argument("--audio-file", type=Path, nargs="+", default=None, metavar="WAV",
                     help="speak to the robots from WAV files, one user turn each")
    run.add_argument("--audio", action="store_true", help="speak to the robots through the microphone")
    run.add_argument("--quiet", action="store_true", help="print only the robots' lines")
    run.set_defaults(func=_run)
    replay = subparsers.add_parser("replay", help="print a transcript readably")
    replay.add_argument("transcript", type=Path)
    replay.add_argument("--details", action="store_true", help="also show observations, scores and timings")
    replay.set_defaults(func=_replay)


def make_run_dir(base: Path) -> Path:
    stamp = time.strftime("%Y%m%d-%H%M%S")
    path = base / stamp
    n = 1
    while path.exists():
        n += 1
        path = base / f"{stamp}-{n}"
    path.mkdir(parents=True)
    return path


def _overrides(
    args: argparse.Namespace, extra: dict[str, dict[str, Any]] | None = None
) -> dict[str, dict[str, Any]]:
    out: dict[str, dict[str, Any]] = {k: dict(v) for k, v in (extra or {}).items()}
    if args.coordination:
        out.setdefault("session", {})["coordination"] = args.coordination
    if args.memory:
        out.setdefault("memory", {})["long_term"] = args.memory == "on"
    return out


def open_runtime(
    cfg: AppConfig,
    transcript: Path | None,
    echo: Callable[[str], None] | None,
    components: Components | None = None,
) -> tuple[Session, Callable[[], None]]:
    """Builds a session with the gate and executor the config asks for. Returns (session, cleanup).

    Whatever was opened before a failure (the twin, a spawned nao_client) is closed again before the
    error propagates, so a failed start never leaves a child process behind.
    """
    from m2hri_edge.session import build_session, load_components

    components = components or load_components(cfg)
    with contextlib.ExitStack() as stack:
        gate, executor = _open_execution(cfg, echo, stack)
        from m2hri_edge.perception import Perception

        camera = None
        if cfg.perception.camera == "twin":
            if gate is None:
                raise ConfigError(f"{cfg.source}: perception.camera = \"twin\" needs twin.enabled = true")
            camera = gate.head_camera
        session = build_session(cfg, components, executor=executor, gate=gate, perception=Perception(cfg),
                                transcript_path=transcript, echo=echo, camera=camera)
        closers = stack.pop_all()

    def cleanup() -> None:
        try:
            session.close()
        finally:
            closers.close()

    return session, cleanup


def _open_execution(
    cfg: AppConfig, echo: Callable[[str], None] | None, stack: contextlib.ExitStack
) -> tuple[TwinGate | None, Executor]:
    """The twin gate (or None) and the executor; each one opened is registered on ``stack`` to close."""
    gate: TwinGate | None = None
    executor: Executor | None = None
    bridged = cfg.execution.executor == "bridge"
    if cfg.twin.enabled or cfg.execution.executor != "recording":
        from m2hri_edge.execution.twin import TwinExecutor, TwinGate

        key = None
        if bridged:
            # nao_client checks the twin's approvals with the key shared through the bridge's keys_dir
            from m2hri_edge.bridge.executor import bridge_approval_key

            key = bridge_approval_key(cfg)
        gate = TwinGate(cfg, approval_key=key)
        stack.callback(gate.close)
        if cfg.execution.executor == "twin":
            executor = TwinExecutor(gate)
    if bridged:
        from m2hri_edge.bridge.executor import open_bridge_executor

        # the bridge closes before the gate (its mirror writes into the gate's world)
        executor, close_bridge = open_bridge_executor(cfg, echo=echo, gate=gate)
        stack.callback(close_bridge)
    if executor is None:
        from m2hri_edge.execution.base import RecordingExecutor

        executor = RecordingExecutor(echo)
    return gate, executor


def _start_errors() -> tuple[type[BaseException], ...]:
    """What a start can fail with because of the config or the machine, reported without a traceback."""
    from m2hri_edge.backends.base import BackendError
    from m2hri_edge.memory.persist import MemoryStoreError
    from m2hri_edge.models import ModelError
    from m2hri_wire.keys import KeyFileError
    from m2hri_wire.security import SecurityError

    return ConfigError, ModelError, SecurityError, KeyFileError, MemoryStoreError, BackendError, OSError


def _prepare(args: argparse.Namespace) -> tuple[AppConfig, Any]:
    """The config and scenario of a run, checked before anything loads; raises ConfigError/ScenarioError."""
    from m2hri_edge.preflight import check_runtime
    from m2hri_edge.scenario import load_scenario

    scenario = load_scenario(args.script) if args.script else None
    try:
        cfg = load_config(args.config, _overrides(args, scenario.config_overrides if scenario else None))
    except ConfigError as exc:
        if scenario and scenario.config_overrides:
            raise ConfigError(f"{exc} (the overrides are {args.script}: config_overrides)") from None
        raise
    if scenario:
        scenario = load_scenario(args.script, {a.name for a in cfg.agents})
    audio = bool(args.audio or args.audio_file or (scenario and any(t.audio for s in scenario.sessions
                                                                    for t in s.turns)))
    for wav in args.audio_file or ():
        if not wav.is_file():
            raise ConfigError(f"--audio-file: no such file {str(wav)!r}")
    check_runtime(cfg, runs_dir=args.runs_dir, audio=audio)
    return cfg, scenario


def _run(args: argparse.Namespace) -> int:
    logging.basicConfig(level=logging.WARNING, format="%(levelname)s %(name)s: %(message)s")
    try:
        cfg, scenario = _prepare(args)
    except (ConfigError, ValueError) as exc:  # ScenarioError is a ValueError
        print(f"error: {exc}", file=sys.stderr)
        return 2
    with _terminate_on_sigterm():
        try:
            run_dir = make_run_dir(args.runs_dir or Path(cfg.session.runs_dir))
            transcript = run_dir / "transcript.jsonl"
            print(f"loading models for {', '.join(a.name for a in cfg.agents)} ...", file=sys.stderr)
            session, cleanup = open_runtime(cfg, transcript, echo=print)
        except CpuMismatchError as exc:  # this machine's llama.cpp build, not the config
            print(f"error: {exc}", file=sys.stderr)
            return 2
        except _start_errors() as exc:
            message = str(exc) if cfg.source in str(exc) else f"{cfg.source}: could not start: {exc}"
            print(f"error: {message}", file=sys.stderr)
            return 2
        except RuntimeError as exc:  # nao_client did not start or answer: its own log is quoted
            print(f"error: could not start: {exc}", file=sys.stderr)
            return 1
        try:
            code = _converse(session, scenario, cfg, args)
        finally:
            cleanup()
    print(f"transcript: {transcript}", file=sys.stderr)
    return code


def _converse(session: Session, scenario: Scenario | None, cfg: AppConfig, args: argparse.Namespace) -> int:
    # the robots take the floor once their system prompts are evaluated, not on the user's first turn
    session.ready()
    if args.audio_file:
        return _audio_files(session, args.audio_file)
    if args.audio:
        return _microphone(session, cfg)
    if scenario is None:
        return _interactive(session)
    return _scripted(session, scenario, quiet=args.quiet)


@contextlib.contextmanager
def _terminate_on_sigterm() -> Iterator[None]:
    """SIGTERM unwinds like Ctrl-C, so every ``finally`` runs and nao_client is stopped with the run."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def terminate(signum: int, frame: Any) -> None:
        signal.signal(signal.SIGTERM, signal.SIG_IGN)  # the cleanup itself must not be cut short
        raise SystemExit(128 + signum)

    previous = signal.signal(signal.SIGTERM, terminate)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _interactive(session: Session) -> int:
    names = ", ".join(session.agents)
    print(f"Talking with {names}. Type your line; an empty line or Ctrl-D ends the session.", file=sys.stderr)
    while True:
        try:
            line = sys.stdin.buffer.readline()
        except KeyboardInterrupt:
            break
        if not line or not line.strip():
            break
        result = session.turn(line.rstrip(b"\r\n"))
        if not result.decision.selected:
            print(f"  (nobody answers: {result.decision.rule})")
    return 0


def _audio_files(session: Session, paths: list[Path]) -> int:
    for path in paths:
        result = session.turn(audio=path)
        user = next(iter(result.observations.values())).user_id if result.observations else "user"
        print(f"{user}: {result.text or '(nothing heard)'}")
        for problem in result.problems:
            print(f"  ({problem})")
    return 0


def _microphone(session: Session, cfg: AppConfig) -> int:
    from m2hri_edge.perception.microphone import open_speech_input

    def barge_in(agent: str) -> None:
        # the user talking over a robot stops its motion and speech at once
        session.stop()

    speech = open_speech_input(cfg.perception, on_barge_in=barge_in)
    if hasattr(session.executor, "speech_activity"):
        # the twin and bridge executors say when a robot talks, so its voice goes to barge-in detection
        session.executor.speech_activity = speech
    print("Listening; Ctrl-C ends the session.", file=sys.stderr)
    try:
        while True:
            utterance = speech.next_utterance(timeout_s=None)
            if utterance is None:
                break
            session.note_interruption(speech.pop_interrupted())
            session.turn(audio=utterance.audio)
    except KeyboardInterrupt:
        pass
    finally:
        speech.stop()
    return 0


def _scripted(session: Session, scenario: Scenario, *, quiet: bool) -> int:
    from tqdm import tqdm

    total = sum(len(s.turns) for s in scenario.sessions)
    expected = matched = 0
    bar = tqdm(total=total, desc=scenario.name, unit="turn", file=sys.stderr, disable=quiet)
    for i, scripted in enumerate(scenario.sessions):
        if i:
            session.reset(scripted.user_id)
        for turn in scripted.turns:
            if not quiet:
                tqdm.write(f"{scripted.user_id}: {turn.say}")
            result = session.turn(turn.say, user_id=scripted.user_id, audio=turn.audio,
                                  frames=_frames(turn.images) if turn.images else None)
            if turn.expect is not None:
                expected += 1
                ok = set(result.speakers) == set(turn.expect)
                matched += ok
                session.transcript.write("expectation", result.turn, expect=list(turn.expect),
                                         answered=list(result.speakers), ok=ok)
            bar.update(1)
    bar.close()
    if expected:
        print(f"expected responders matched in {matched}/{expected} turns", file=sys.stderr)
    return 0


def _frames(images: dict[str, Path]) -> dict[str, Any]:
    from m2hri_edge.perception.sources import load_frames

    return {agent: load_frames(p) for agent, p in images.items()}


def _replay(args: argparse.Namespace) -> int:
    try:
        lines = args.transcript.read_text(encoding="utf-8").splitlines()
    except OSError as exc:
        print(f"error: cannot read {args.transcript}: {exc.strerror}", file=sys.stderr)
        return 2
    for n, raw in enumerate(lines, 1):
        try:
            rec = json.loads(raw)
        except json.JSONDecodeError:
            print(f"{args.transcript}:{n}: not JSON, skipped", file=sys.stderr)
            continue
        print(format_record(rec, details=args.details), end="")
    return 0


def format_record(rec: dict[str, Any], *, details: bool = False) -> str:
    """One transcript record as text ("" for records shown only with details)."""
    kind, turn = rec.get("type"), rec.get("turn")
    if kind == "session_start":
        agents = ", ".join(f"{a['name']} ({a['robot_id']})" for a in rec.get("agents", []))
        return f"=== session {rec.get('session_id', '')} {agents}\n"
    if kind == "user":
        return f"\n[{turn}] {rec.get('user_id', 'user')}: {rec.get('text', '')}\n"
    if kind == "decision":
        d = rec["decision"]
        who = ", ".join(d["selected"]) or "nobody"
        out = f"    -> {who} ({d['rule']})\n"
        if details:
            out += "".join(f"       {s['agent']}: r={s['score']:.2f} {s['reason']}\n" for s in d["scores"])
        return out
    if kind == "execution":
        r = rec["result"]
        a = r["action"]
        mark = "" if r["ok"] else f"  [FAILED: {r.get('detail', '')}]"
        if a["name"] == "speak":
            return f"  {rec['agent']}: {a['params'].get('text', '')}{mark}\n"
        args = ", ".join(f"{k}={v}" for k, v in a["params"].items())
        return f"  {rec['agent']} *{a['name']}({args})*{mark}\n"
    if kind == "verdict" and not rec.get("accepted"):
        reasons = ", ".join(rec.get("reasons", []))
        return f"    twin rejected {rec['action']['name']} for {rec['agent']}: {reasons}\n"
    if kind == "policy" and rec["policy"].get("fallback"):
        return f"    {rec['agent']}: planner fell back ({'; '.join(rec['policy'].get('errors', []))[:160]})\n"
    if details and kind == "observation":
        return f"    {rec['agent']} sees: {rec['observation'].get('cues', {})}\n"
    if details and kind == "timing":
        return "    timing: " + ", ".join(f"{k}={v:.2f}s" for k, v in rec["stages"].items()) + "\n"
    if kind == "session_end":
        return "=== end\n"
    return ""
