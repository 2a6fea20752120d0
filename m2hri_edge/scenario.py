"""Scripted scenarios: YAML files of user turns, who is addressed and who should answer.

Format::

    name: greeting
    description: ...
    config_overrides: {memory: {long_term: true}}   # optional, section -> {key: value}
    sessions:                                        # or a top-level `turns:` list for one session
      - user_id: alex
        turns:
          - say: "Nova, hello!"
            addressed: [Nova]      # optional
            expect: [Nova]         # optional: who should answer ([] = nobody)
            audio: fixtures/hello.wav   # optional, relative to the scenario file
            images: {Nova: fixtures/face.png}  # optional
            checks: {recall: [teal]}    # optional: words the answers should contain
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

_TURN_KEYS = {"say", "audio", "images", "addressed", "expect", "checks"}


class ScenarioError(ValueError):
    """A scenario file is malformed; the message names the file and the entry."""


@dataclass(frozen=True)
class ScriptedTurn:
    say: str
    audio: Path | None = None
    images: dict[str, Path] = field(default_factory=dict)
    addressed: tuple[str, ...] | None = None
    expect: tuple[str, ...] | None = None
    recall: tuple[str, ...] = ()


@dataclass(frozen=True)
class ScriptedSession:
    user_id: str
    turns: tuple[ScriptedTurn, ...]


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    sessions: tuple[ScriptedSession, ...]
    config_overrides: dict[str, dict[str, Any]]
    path: Path


def _names(value: Any, where: str) -> tuple[str, ...] | None:
    if value is None:
        return None
    if not isinstance(value, list) or not all(isinstance(v, str) for v in value):
        raise ScenarioError(f"{where}: expected a list of agent names, got {value!r}")
    return tuple(value)


def load_scenario(path: str | Path, agent_names: set[str] | None = None) -> Scenario:
    """Reads and checks a scenario; agent names in it must exist when ``agent_names`` is given."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise ScenarioError(f"{path}: not valid YAML: {exc}") from None
    if not isinstance(data, dict):
        raise ScenarioError(f"{path}: expected a mapping with name and sessions or turns")
    if "turns" in data and "sessions" in data:
        raise ScenarioError(f"{path}: use either turns or sessions, not both")
    raw_sessions = data.get("sessions") or [{"user_id": data.get("user_id", "participant"), "turns": data.get("turns")}]
    if not isinstance(raw_sessions, list):
        raise ScenarioError(f"{path}: sessions must be a list")
    sessions = []
    for si, rs in enumerate(raw_sessions):
        where = f"{path}: sessions[{si}]"
        if not isinstance(rs, dict) or not isinstance(rs.get("turns"), list) or not rs["turns"]:
            raise ScenarioError(f"{where}: needs a non-empty turns list")
        turns = []
        for ti, rt in enumerate(rs["turns"]):
            tw = f"{where}.turns[{ti}]"
            if isinstance(rt, str):
                rt = {"say": rt}
            if not isinstance(rt, dict):
                raise ScenarioError(f"{tw}: expected a mapping with say")
            unknown = sorted(set(rt) - _TURN_KEYS)
            if unknown:
                raise ScenarioError(f"{tw}: unknown key {unknown[0]!r}; allowed: {', '.join(sorted(_TURN_KEYS))}")
            say = rt.get("say", "")
            if not isinstance(say, str):
                raise ScenarioError(f"{tw}.say: expected text, got {say!r}")
            if not say and "audio" not in rt:
                raise ScenarioError(f"{tw}: needs say or audio")
            addressed, expect = _names(rt.get("addressed"), f"{tw}.addressed"), _names(rt.get("expect"), f"{tw}.expect")
            if agent_names is not None:
                for n in (addressed or ()) + (expect or ()):
                    if n not in agent_names:
                        raise ScenarioError(f"{tw}: unknown agent {n!r}; agents are {', '.join(sorted(agent_names))}")
            images = {str(k): path.parent / str(v) for k, v in (rt.get("images") or {}).items()}
            checks = rt.get("checks") or {}
            recall = tuple(str(w) for w in checks.get("recall", ())) if isinstance(checks, dict) else ()
            turns.append(ScriptedTurn(say, path.parent / rt["audio"] if rt.get("audio") else None, images,
                                      addressed, expect, recall))
        user = rs.get("user_id", "participant")
        if not isinstance(user, str) or not user.strip():
            raise ScenarioError(f"{where}.user_id: expected a non-empty name")
        sessions.append(ScriptedSession(user, tuple(turns)))
    overrides = data.get("config_overrides") or {}
    if not isinstance(overrides, dict) or not all(isinstance(v, dict) for v in overrides.values()):
        raise ScenarioError(f"{path}: config_overrides must map sections to tables")
    return Scenario(str(data.get("name") or path.stem), str(data.get("description") or ""), tuple(sessions),
                    overrides, path)
