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

_TOP_KEYS = {"name", "description", "config_overrides", "sessions", "turns", "user_id"}
_SESSION_KEYS = {"user_id", "turns"}
_TURN_KEYS = {"say", "audio", "images", "addressed", "expect", "checks"}
_CHECK_KEYS = {"recall"}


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


def _unknown(data: dict[str, Any], allowed: set[str], where: str) -> None:
    unknown = sorted(str(k) for k in set(data) - allowed)
    if unknown:
        raise ScenarioError(f"{where}: unknown key {unknown[0]!r}; allowed: {', '.join(sorted(allowed))}")


def _file(base: Path, value: Any, where: str) -> Path:
    """A file named relative to the scenario; it must exist now, not when its turn comes."""
    if not isinstance(value, str) or not value.strip():
        raise ScenarioError(f"{where}: expected a file path, got {value!r}")
    path = base / value
    if not path.is_file():
        raise ScenarioError(f"{where}: no such file {str(path)!r}")
    return path


def _images(base: Path, value: Any, where: str, agent_names: set[str] | None) -> dict[str, Path]:
    if value is None:
        return {}
    if not isinstance(value, dict):
        raise ScenarioError(f"{where}: expected a mapping of agent name to image file, got {value!r}")
    for agent in value:
        if agent_names is not None and agent not in agent_names:
            raise ScenarioError(
                f"{where}: unknown agent {agent!r}; agents are {', '.join(sorted(agent_names))}"
            )
    return {str(k): _file(base, v, f"{where}.{k}") for k, v in value.items()}


def _recall(value: Any, where: str) -> tuple[str, ...]:
    if value is None:
        return ()
    if not isinstance(value, dict):
        raise ScenarioError(f"{where}: expected a mapping such as {{recall: [teal]}}, got {value!r}")
    _unknown(value, _CHECK_KEYS, where)
    words = value.get("recall", [])
    if not isinstance(words, list) or not all(isinstance(w, str | int | float) for w in words):
        raise ScenarioError(f"{where}.recall: expected a list of words, got {words!r}")
    return tuple(str(w) for w in words)


def _turn(rt: Any, tw: str, base: Path, agent_names: set[str] | None) -> ScriptedTurn:
    if isinstance(rt, str):
        rt = {"say": rt}
    if not isinstance(rt, dict):
        raise ScenarioError(f"{tw}: expected a mapping with say")
    _unknown(rt, _TURN_KEYS, tw)
    say = rt.get("say", "")
    if not isinstance(say, str):
        raise ScenarioError(f"{tw}.say: expected text, got {say!r}")
    if not say and rt.get("audio") is None:
        raise ScenarioError(f"{tw}: needs say or audio")
    addressed, expect = (
        _names(rt.get("addressed"), f"{tw}.addressed"),
        _names(rt.get("expect"), f"{tw}.expect"),
    )
    if agent_names is not None:
        for key, names in (("addressed", addressed), ("expect", expect)):
            for n in names or ():
                if n not in agent_names:
                    raise ScenarioError(
                        f"{tw}.{key}: unknown agent {n!r}; agents are {', '.join(sorted(agent_names))}"
                    )
    audio = _file(base, rt["audio"], f"{tw}.audio") if rt.get("audio") is not None else None
    return ScriptedTurn(say, audio, _images(base, rt.get("images"), f"{tw}.images", agent_names),
                        addressed, expect, _recall(rt.get("checks"), f"{tw}.checks"))


def _read(path: Path) -> Any:
    try:
        return yaml.safe_load(path.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ScenarioError(f"{path}: cannot read: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{path}: not UTF-8 text (byte {exc.start}): save the file as UTF-8") from None
    except yaml.YAMLError as exc:
        raise ScenarioError(f"{path}: not valid YAML: {exc}") from None


def load_scenario(path: str | Path, agent_names: set[str] | None = None) -> Scenario:
    """Reads and checks a scenario; agent names in it must exist when ``agent_names`` is given.

    Audio and image files must exist when the scenario is loaded, so a run never fails half way.
    """
    path = Path(path)
    data = _read(path)
    if not isinstance(data, dict):
        raise ScenarioError(f"{path}: expected a mapping with name and sessions or turns")
    if "turns" not in data and "sessions" not in data and ("conditions" in data or "kind" in data):
        raise ScenarioError(f"{path}: this is a study block, not a scenario; run it with `m2hri study run`")
    _unknown(data, _TOP_KEYS, str(path))
    if "turns" in data and "sessions" in data:
        raise ScenarioError(f"{path}: use either turns or sessions, not both")
    for key in ("name", "description"):
        if data.get(key) is not None and not isinstance(data[key], str):
            raise ScenarioError(f"{path}: {key}: expected text, got {data[key]!r}")
    raw_sessions = data.get("sessions") or [
        {"user_id": data.get("user_id", "participant"), "turns": data.get("turns")}
    ]
    if not isinstance(raw_sessions, list):
        raise ScenarioError(f"{path}: sessions: expected a list")
    sessions = []
    for si, rs in enumerate(raw_sessions):
        where = f"{path}: sessions[{si}]"
        if not isinstance(rs, dict) or not isinstance(rs.get("turns"), list) or not rs["turns"]:
            raise ScenarioError(f"{where}.turns: needs a non-empty turns list")
        _unknown(rs, _SESSION_KEYS, where)
        turns = tuple(
            _turn(rt, f"{where}.turns[{ti}]", path.parent, agent_names) for ti, rt in enumerate(rs["turns"])
        )
        user = rs.get("user_id", "participant")
        if not isinstance(user, str) or not user.strip():
            raise ScenarioError(f"{where}.user_id: expected a non-empty name")
        sessions.append(ScriptedSession(user, turns))
    overrides = data.get("config_overrides") or {}
    if not isinstance(overrides, dict) or not all(isinstance(v, dict) for v in overrides.values()):
        raise ScenarioError(f"{path}: config_overrides: must map sections to tables")
    return Scenario(str(data.get("name") or path.stem), str(data.get("description") or ""), tuple(sessions),
                    overrides, path)
