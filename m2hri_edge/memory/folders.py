"""Each agent's memory folder: its name checked, the agents found under a data dir, the lock against a
second process and who holds it."""

from __future__ import annotations

import fcntl
import json
import os
import re
import sys
from pathlib import Path
from typing import Any

from m2hri_edge.memory.persist import JOURNAL_NAME, SNAPSHOT_NAME, MemoryStoreError
from m2hri_edge.memory.records import KINDS

_SAFE_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$")


def agent_dir(data_dir: str | Path, agent_name: str) -> Path:
    """``<data_dir>/<agent_name>``, refusing names that are not a plain folder name."""
    if not _SAFE_NAME.match(agent_name) or agent_name in (".", ".."):
        raise ValueError(
            f"agent name {agent_name!r} cannot name a memory folder; use letters, digits, '_', '-', '.'"
        )
    return Path(data_dir) / agent_name


def list_agents(data_dir: str | Path) -> list[str]:
    """Agents that have a memory folder under ``data_dir``."""
    root = Path(data_dir)
    if not root.is_dir():
        return []
    return sorted(
        p.name
        for p in root.iterdir()
        if p.is_dir() and any((p / k / f).exists() for k in KINDS for f in (SNAPSHOT_NAME, JOURNAL_NAME))
    )


class MemoryLockedError(MemoryStoreError):
    """Another process has this agent's memory open.

    Attributes:
        holder: who holds the lock as recorded in its lock file ({"pid", "argv"}), or {} when unknown.
    """

    def __init__(self, message: str, holder: dict[str, Any] | None = None) -> None:
        super().__init__(message)
        self.holder = holder or {}


def _write_holder(fd: int) -> None:
    # who holds the lock, so a refused `memory forget` can name the session to go through; the command
    # words only, never its options (`memory forget --user alice` must not leave alice's id behind)
    words = [os.path.basename(sys.argv[0]) if sys.argv else "python"]
    for arg in sys.argv[1:4]:
        if arg.startswith("-"):
            break
        words.append(arg)
    os.ftruncate(fd, 0)
    os.pwrite(fd, json.dumps({"pid": os.getpid(), "argv": words}).encode(), 0)


def lock_holder(directory: Path) -> dict[str, Any]:
    """The live process recorded in an agent folder's lock file, or {} (none recorded, or it is gone)."""
    try:
        info = json.loads((directory / ".lock").read_text(encoding="utf-8") or "{}")
        pid = int(info["pid"])
        os.kill(pid, 0)
    except (OSError, ValueError, KeyError, TypeError):
        return {}
    return {"pid": pid, "argv": [str(a) for a in info.get("argv", [])]}


def describe_holder(holder: dict[str, Any]) -> str:
    """' by pid N (m2hri console ...)' for a message, or '' when unknown."""
    if not holder:
        return ""
    return (
        f" by pid {holder['pid']} ({' '.join(holder['argv'])})"
        if holder.get("argv")
        else f" by pid {holder['pid']}"
    )


def lock_folder(directory: Path) -> int:
    """Takes ``directory``'s lock for this process and records who holds it; returns the lock file's fd.

    Raises:
        MemoryLockedError: another process holds it (named in the message when its lock file says who).
    """
    fd = os.open(directory / ".lock", os.O_RDWR | os.O_CREAT, 0o600)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        os.close(fd)
        holder = lock_holder(directory)
        raise MemoryLockedError(
            f"{directory}: this agent's memory is open in another process{describe_holder(holder)}; "
            f"close it first",
            holder,
        ) from None
    _write_holder(fd)
    return fd
