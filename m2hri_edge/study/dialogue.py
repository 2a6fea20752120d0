"""A session transcript read back as a listener follows it: user turns, and what each robot said and did.

``m2hri_edge.session.Transcript`` writes one JSON object per line (``session_start``, ``user``, ``decision``,
``policy``, ``execution``, ...). Only those four kinds matter here; the others are skipped.
"""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from m2hri_edge.datafiles import DataFileError, read_jsonl


class TranscriptError(DataFileError):
    """A file is missing or is not a session transcript; the message names the file and what was wrong."""


@dataclass(frozen=True)
class RobotLine:
    """One robot's answer in one user turn: its words and the motions it performed."""

    file: str
    session: int
    turn: int
    agent: str
    speech: str
    motions: tuple[dict[str, Any], ...] = ()

    @property
    def key(self) -> tuple[str, int, str]:
        """(file name, turn, agent): how a labelled line is matched."""
        return (self.file, self.turn, self.agent)


@dataclass
class UserTurn:
    """A user's line and the robots' answers to it, in the order they were planned."""

    file: str
    session: int
    turn: int
    user_id: str
    text: str
    lines: list[RobotLine] = field(default_factory=list)
    first_in_session: bool = False
    last_in_session: bool = False


@dataclass(frozen=True)
class Dialogue:
    """One transcript file: the robots' names and the user turns in order."""

    path: Path
    agents: tuple[str, ...]
    turns: tuple[UserTurn, ...]

    @property
    def lines(self) -> list[RobotLine]:
        return [line for turn in self.turns for line in turn.lines]


_MOTIONS = frozenset({"gesture", "posture", "head", "walk_to", "turn"})


@dataclass(frozen=True)
class Finding:
    """One flagged line; ``line.speech`` is "" when the robot said nothing."""

    check: str
    line: RobotLine
    reason: str


@dataclass(frozen=True)
class CheckResult:
    check: str
    checked: int
    findings: tuple[Finding, ...]


def load_dialogue(path: str | Path) -> Dialogue:
    """Reads a transcript written by ``m2hri run`` (or the study runner).

    Raises:
        TranscriptError: the file is missing, unreadable, has a line that is not JSON, or has no
            ``session_start`` record (so it is not a transcript).
    """
    path = Path(path)
    records = _read_records(path)
    # runs are folders of transcript.jsonl: the folder tells them apart
    label = f"{path.parent.name}/{path.name}" if path.name == "transcript.jsonl" else path.name
    agents: list[str] = []
    turns: list[UserTurn] = []
    failed: set[tuple[int, str, str]] = set()
    executed: dict[int, list[dict[str, Any]]] = {}  # turn -> what ran, for transcripts without policy records
    session = -1
    for rec in records:
        kind = rec.get("type")
        if kind == "session_start":
            session += 1
            for agent in rec.get("agents") or []:
                name = agent.get("name") if isinstance(agent, dict) else None
                if isinstance(name, str) and name not in agents:
                    agents.append(name)
        elif kind == "user" and session >= 0:
            turns.append(UserTurn(label, session, int(rec.get("turn", 0)), str(rec.get("user_id") or ""),
                                  str(rec.get("text") or "")))
        elif kind == "policy" and turns and rec.get("turn") == turns[-1].turn:
            turns[-1].lines.append(_robot_line(label, turns[-1], rec))
        elif kind == "execution" and not rec.get("cue"):
            result = rec.get("result") or {}
            if result.get("ok") is False:
                failed.add(
                    (int(rec.get("turn", 0)), str(result.get("agent")), json.dumps(result.get("action")))
                )
            elif turns and rec.get("turn") == turns[-1].turn:
                executed.setdefault(turns[-1].turn, []).append(result)
    if session < 0:
        raise TranscriptError(f"{path}: not a session transcript (no session_start record)")
    _from_executions(turns, executed)
    _drop_failed(turns, failed)
    _mark_ends(turns)
    return Dialogue(path, tuple(agents), tuple(turns))


def _read_records(path: Path) -> list[dict[str, Any]]:
    return read_jsonl(path, "transcript record", required=("type",), error=TranscriptError)


def _robot_line(file: str, turn: UserTurn, rec: dict[str, Any]) -> RobotLine:
    policy = rec.get("policy") or {}
    actions = [a for a in policy.get("actions") or [] if isinstance(a, dict)]
    speech = " ".join(
        str((a.get("params") or {}).get("text", "")) for a in actions if a.get("name") == "speak"
    )
    motions = tuple(a for a in actions if a.get("name") in _MOTIONS)
    return RobotLine(file, turn.session, turn.turn, str(rec.get("agent") or policy.get("agent") or ""),
                     speech.strip(), motions)


def _from_executions(turns: list[UserTurn], executed: dict[int, list[dict[str, Any]]]) -> None:
    """A turn with no policy record (a trimmed transcript) is read from the actions that ran."""
    for turn in turns:
        if turn.lines or turn.turn not in executed:
            continue
        by_agent: dict[str, list[dict[str, Any]]] = {}
        for result in executed[turn.turn]:
            by_agent.setdefault(str(result.get("agent") or ""), []).append(result.get("action") or {})
        for agent, actions in by_agent.items():
            turn.lines.append(_robot_line(turn.file, turn, {"agent": agent, "policy": {"actions": actions}}))


def _drop_failed(turns: list[UserTurn], failed: set[tuple[int, str, str]]) -> None:
    """A motion the robot did not perform (the twin or the robot refused it) does not count as done."""
    if not failed:
        return
    for turn in turns:
        for i, line in enumerate(turn.lines):
            kept = tuple(m for m in line.motions if (line.turn, line.agent, json.dumps(m)) not in failed)
            if kept != line.motions:
                turn.lines[i] = RobotLine(line.file, line.session, line.turn, line.agent, line.speech, kept)


def _mark_ends(turns: list[UserTurn]) -> None:
    for i, turn in enumerate(turns):
        turn.first_in_session = i == 0 or turns[i - 1].session != turn.session
        turn.last_in_session = i == len(turns) - 1 or turns[i + 1].session != turn.session
