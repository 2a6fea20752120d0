"""Forgetting a user outside the memory stores: session transcripts, study run folders and their videos.

A transcript (``runs/<timestamp>/transcript.jsonl``, a study run's ``session-N.jsonl``, the console's
transcript) keeps what each user said and what the robots answered. For a forgotten user every record of
a turn that user spoke in keeps its shape (type, turn, time, keys, numbers, action and agent names) but
every other string becomes ``[forgotten]``; in the other turns only strings equal to the user's id are
replaced. Each file is rewritten atomically (temporary file, fsync, rename), so a crash leaves the old
file or the redacted one. A rendered video beside a redacted transcript shows the robots' replies to
that user and is deleted. Memory folders inside run folders (a study run's ``memory/``) are found here
so the caller can forget the user in them too.
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from m2hri_edge.memory.persist import JOURNAL_NAME, SNAPSHOT_NAME

REDACTED = "[forgotten]"
# string fields that say what happened, never what anyone said: kept in a forgotten user's turns
_KEEP_KEYS = frozenset(
    {
        "type",
        "agent",
        "agents",
        "selected",
        "speakers",
        "robot_id",
        "name",
        "rule",
        "reasons",
        "kind",
        "source",
        "status",
        "mode",
        "control",
        "memory_kind",
        "session_id",
    }
)
# session bookkeeping written at a turn number without belonging to that turn's user
_NOT_A_TURN = frozenset({"session_start", "session_end"})


@dataclass
class TranscriptReport:
    """What :func:`redact_transcripts` did.

    Attributes:
        rewritten: transcript -> lines changed.
        videos_deleted: videos rendered from a rewritten transcript.
        skipped: file -> why it was left as it is (unreadable, or possibly still being written).
    """

    rewritten: dict[Path, int] = field(default_factory=dict)
    videos_deleted: list[Path] = field(default_factory=list)
    skipped: dict[Path, str] = field(default_factory=dict)


def _walk_files(roots: Iterable[Path], pattern: str) -> Iterator[Path]:
    seen: set[Path] = set()
    for root in roots:
        if not root.is_dir():
            continue
        for path in sorted(root.rglob(pattern)):
            real = path.resolve()
            if path.is_file() and not path.is_symlink() and real not in seen:
                seen.add(real)
                yield path


def memory_dirs_under(roots: Iterable[Path]) -> list[Path]:
    """Memory data dirs (``<data_dir>/<agent>/<kind>/snapshot.m2m``) found inside run folders."""
    found: set[Path] = set()
    for name in (SNAPSHOT_NAME, JOURNAL_NAME):
        for path in _walk_files(roots, name):
            found.add(path.parent.parent.parent)
    return sorted(found)


def _owned_turns(records: list[dict[str, Any] | None], user_id: str) -> set[Any]:
    turns = set()
    for rec in records:
        if rec is None:
            continue
        obs = rec.get("observation")
        if (rec.get("type") == "user" and rec.get("user_id") == user_id) or (
            isinstance(obs, dict) and obs.get("user_id") == user_id
        ):
            turns.add(rec.get("turn"))
    return turns


def _scrub(value: Any, user_id: str, *, whole: bool, key: str = "") -> Any:
    """``value`` with the user's strings replaced: every string (``whole``) or the user's id only."""
    if isinstance(value, dict):
        return {k: _scrub(v, user_id, whole=whole, key=str(k)) for k, v in value.items()}
    if isinstance(value, list):
        return [_scrub(v, user_id, whole=whole, key=key) for v in value]
    if isinstance(value, str) and value and key not in _KEEP_KEYS and (whole or value == user_id):
        return REDACTED  # a kept key is structure (a record type may read "user" like a user's id)
    return value


def redact_lines(lines: list[str], user_id: str) -> tuple[list[str], int]:
    """The transcript's lines with ``user_id``'s turns redacted, and how many lines changed."""
    records: list[dict[str, Any] | None] = []
    for line in lines:
        try:
            rec = json.loads(line)
        except ValueError:
            rec = None
        records.append(rec if isinstance(rec, dict) else None)
    owned = _owned_turns(records, user_id)
    out, changed = [], 0
    for line, rec in zip(lines, records, strict=True):
        if rec is None:
            # not a record (a torn last line) in a session the user spoke in: it may hold their words
            new = json.dumps({"type": "unreadable", "redacted": True}) if owned and line.strip() else line
        else:
            whole = rec.get("turn") in owned and rec.get("type") not in _NOT_A_TURN
            scrubbed = _scrub(rec, user_id, whole=whole)
            new = line if scrubbed == rec else json.dumps(scrubbed, ensure_ascii=False)
        changed += new != line
        out.append(new)
    return out, changed


def _looks_like_transcript(lines: list[str]) -> bool:
    for line in lines:
        if line.strip():
            try:
                first = json.loads(line)
            except ValueError:
                return False
            return isinstance(first, dict) and "type" in first and "turn" in first
    return False


def _write_atomic(path: Path, text: str) -> None:
    mode = path.stat().st_mode & 0o777
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    dir_fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)


def _is_finished(lines: list[str]) -> bool:
    for line in reversed(lines):
        if line.strip():
            try:
                return json.loads(line).get("type") == "session_end"
            except (ValueError, AttributeError):
                return False
    return True


def files_open_elsewhere() -> dict[Path, int]:
    """Files other processes of this user hold open (Linux ``/proc``), with one holder's pid each."""
    found: dict[Path, int] = {}
    proc = Path("/proc")
    if not proc.is_dir():
        return found
    for entry in proc.iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            fds = list((entry / "fd").iterdir())
        except OSError:
            continue  # another user's process, or it just ended
        for fd in fds:
            try:
                found.setdefault(Path(os.readlink(fd)), int(entry.name))
            except OSError:
                continue
    return found


def redact_file(path: Path, user_id: str) -> int:
    """Rewrites one transcript (atomically) with ``user_id``'s turns redacted; returns the lines changed."""
    lines = path.read_text(encoding="utf-8").splitlines()
    new, changed = redact_lines(lines, user_id)
    if changed:
        _write_atomic(path, "\n".join(new) + "\n")
    return changed


def redact_transcripts(
    roots: Iterable[Path], user_id: str, *, skip_unfinished: bool = False, exclude: Iterable[Path] = ()
) -> TranscriptReport:
    """Redacts ``user_id``'s turns from every transcript under ``roots``.

    Args:
        roots: folders searched recursively for ``*.jsonl`` transcripts (e.g. ``runs/``).
        skip_unfinished: also leave transcripts without a ``session_end`` record (a session that may
            still be appending to it, where ``/proc`` cannot tell); they are named in the report.

    A transcript another process holds open is always left and named; ``exclude`` is left silently (the
    caller's own transcript, which it redacts itself).
    """
    report = TranscriptReport()
    busy = files_open_elsewhere()
    excluded = {Path(p).resolve() for p in exclude}
    for path in _walk_files([Path(r) for r in roots], "*.jsonl"):
        if path.resolve() in excluded:
            continue
        holder = busy.get(path.resolve())
        if holder is not None:
            # renaming a file a session still appends to would send its later lines nowhere
            report.skipped[path] = f"open in pid {holder}: its session is still writing it"
            continue
        try:
            lines = path.read_text(encoding="utf-8").splitlines(keepends=False)
        except (OSError, UnicodeDecodeError) as exc:
            report.skipped[path] = f"cannot read: {exc}"
            continue
        if not _looks_like_transcript(lines):
            continue
        if skip_unfinished and not _is_finished(lines):
            report.skipped[path] = "no session_end record: its session may still be running"
            continue
        new, changed = redact_lines(lines, user_id)
        if not changed:
            continue
        _write_atomic(path, "\n".join(new) + "\n")
        report.rewritten[path] = changed
        video = path.with_suffix(".mp4")
        if video.is_file():
            video.unlink()
            report.videos_deleted.append(video)
    return report
