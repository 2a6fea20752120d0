"""Who may change a key file: its owner, and whoever can write the folders above it.

A key is only as safe as the files and folders that hold it, so before a key is used these checks
refuse, naming the path and what is wrong (as OpenSSH's StrictModes does):

- a secret owned by someone other than the current user or root, or that group or others can
  read, write or run;
- a trusted public key (an allow-list entry, the pinned nao_client key) owned by someone else or
  writable by group or others: its owner could let a controller in, or pose as nao_client;
- a folder from the keys folder down to the file that is owned by someone else or writable by
  group or others: whoever can write a folder can replace the files in it.

Folders above the keys folder are not checked (``/tmp`` is world-writable by design).
"""

from __future__ import annotations

import os
import stat
from pathlib import Path


class KeyFileError(RuntimeError):
    """A key file is missing, unsafe or malformed; the message says which file and what to do."""


def _who(uid: int) -> str:
    try:
        import pwd

        return f"uid {uid} ({pwd.getpwuid(uid).pw_name})"
    except (ImportError, KeyError):
        return f"uid {uid}"


def _foreign(st: os.stat_result) -> bool:
    me = os.geteuid() if hasattr(os, "geteuid") else None
    return me is not None and st.st_uid not in (me, 0)


def _owner_error(path: Path, st: os.stat_result, what: str, risk: str) -> KeyFileError:
    me = os.geteuid()
    return KeyFileError(
        f"{what} {path} is owned by {_who(st.st_uid)}, not by you ({_who(me)}) or root; {risk}. "
        f"Refusing to use it: check who put it there, then `chown {me} {path}`"
    )


def check_folder(path: str | Path, what: str = "keys folder") -> None:
    """Refuses a folder owned by someone else or writable by group or others; a missing one passes."""
    p = Path(path)
    try:
        st = p.stat()
    except FileNotFoundError:
        return  # the file inside is reported missing, with how to create it
    if not stat.S_ISDIR(st.st_mode):
        raise KeyFileError(f"{what} {p} is not a folder")
    if _foreign(st):
        raise _owner_error(p, st, what, "its owner could replace the keys in it")
    mode = stat.S_IMODE(st.st_mode)
    if mode & (stat.S_IWGRP | stat.S_IWOTH):
        raise KeyFileError(
            f"{what} {p} is writable by group or others (mode {mode:04o}); anyone could replace "
            f"the keys in it. Run `chmod go-w {p}`"
        )


def check_folders(top: str | Path, folder: str | Path, what: str = "keys folder") -> None:
    """:func:`check_folder` on ``folder`` (called ``what``) and every folder above it up to ``top``.

    When ``folder`` does not lie inside ``top``, only ``folder`` itself is checked.
    """
    top_abs = Path(os.path.abspath(top))
    last = Path(os.path.abspath(folder))
    inside = top_abs in last.parents
    above = [p for p in last.parents if p == top_abs or top_abs in p.parents] if inside else []
    for item in reversed(above):
        check_folder(item, "keys folder")
    check_folder(folder, what)


def check_secret(path: str | Path, what: str = "secret key") -> os.stat_result:
    """Refuses a secret that is missing, not a file, someone else's, or open to group or others."""
    p = Path(path)
    try:
        st = p.stat()
    except FileNotFoundError:
        raise KeyFileError(f"{what} {p} is missing; create it with `m2hri keys generate`") from None
    if not stat.S_ISREG(st.st_mode):
        raise KeyFileError(f"{what} {p} is not a regular file")
    if _foreign(st):
        raise _owner_error(p, st, what, "its owner can read it and replace it")
    mode = stat.S_IMODE(st.st_mode)
    if mode & (stat.S_IRWXG | stat.S_IRWXO):
        how = "readable" if mode & (stat.S_IRGRP | stat.S_IROTH) else "writable or executable"
        raise KeyFileError(
            f"{what} {p} is {how} by group or others (mode {mode:04o}); refusing to start. "
            f"Run `chmod 600 {p}` (and consider the key leaked if others could read it)"
        )
    return st


def check_trusted(path: str | Path, what: str, risk: str) -> None:
    """Refuses a public file that decides who is trusted when someone else could change it."""
    p = Path(path)
    try:
        st = p.stat()
    except FileNotFoundError:
        return  # reading it reports it missing
    if not stat.S_ISREG(st.st_mode):
        raise KeyFileError(f"{what} {p} is not a regular file")
    if _foreign(st):
        raise _owner_error(p, st, what, f"its owner could {risk}")
    mode = stat.S_IMODE(st.st_mode)
    if mode & (stat.S_IWGRP | stat.S_IWOTH):
        raise KeyFileError(
            f"{what} {p} is writable by group or others (mode {mode:04o}); anyone could {risk}. "
            f"Run `chmod go-w {p}`"
        )
