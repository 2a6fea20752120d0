"""Readers for the data files users hand to ``m2hri eval`` / ``m2hri train``: one loop, one kind of error.

Every problem is a :class:`DataFileError` whose message names the file, the line where there is one, and
what was wrong, so a command can print it as one line and exit 2.

Example:
    rows = read_jsonl(Path("items.jsonl"), "addressee item", required=("text", "addressee"))
"""

from __future__ import annotations

import argparse
import gzip
import json
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any


class DataFileError(ValueError):
    """A data file is missing or not in the expected format; the message says which file and where."""


def _read_text(path: Path, what: str, error: type[DataFileError]) -> str:
    if not path.is_file():
        raise error(f"{path}: a folder, not a file of {what}" if path.is_dir() else f"{path}: no such file")
    try:
        if path.suffix == ".gz":
            with gzip.open(path, "rt", encoding="utf-8") as fh:
                return fh.read()
        return path.read_text(encoding="utf-8")
    except (OSError, EOFError, UnicodeDecodeError) as exc:
        raise error(f"{path}: unreadable as UTF-8 text ({exc})") from None


def numbered_jsonl(path: str | Path, what: str, *, required: Sequence[str] = (),
                   error: type[DataFileError] = DataFileError) -> list[tuple[int, dict[str, Any]]]:
    """(line number, object) for every non-blank line of a JSON Lines file (plain or ``.gz``).

    Raises:
        DataFileError (or ``error``): the file is missing or unreadable, a line is not JSON, not an object,
            or lacks one of the ``required`` keys.
    """
    path = Path(path)
    text = _read_text(path, what, error)
    rows = []
    for n, line in enumerate(text.splitlines(), start=1):
        if not line.strip():
            continue
        try:
            row = json.loads(line)
        except json.JSONDecodeError as exc:
            raise error(f"{path}: line {n}: not JSON ({exc.msg}){_whole_json_hint(text, what)}") from None
        if not isinstance(row, dict):
            raise error(f"{path}: line {n}: expected a JSON object (one {what} a line), got a JSON "
                        f"{_kind(row)}{_whole_json_hint(text, what)}")
        missing = [k for k in required if k not in row]
        if missing:
            raise error(f"{path}: line {n}: the {what} lacks {', '.join(map(repr, missing))}")
        rows.append((n, row))
    return rows


def read_jsonl(path: str | Path, what: str, *, required: Sequence[str] = (),
               error: type[DataFileError] = DataFileError) -> list[dict[str, Any]]:
    """The objects of a JSON Lines file, in order; see :func:`numbered_jsonl` for the checks."""
    return [row for _, row in numbered_jsonl(path, what, required=required, error=error)]


def read_json(path: str | Path, what: str, *, expect: type = object,
              error: type[DataFileError] = DataFileError) -> Any:
    """One JSON document; ``expect`` (``list`` or ``dict``) is the type its top level must have.

    Raises:
        DataFileError (or ``error``): missing, unreadable, not JSON (with its line), or of another type.
    """
    path = Path(path)
    text = _read_text(path, what, error)
    try:
        data = json.loads(text)
    except json.JSONDecodeError as exc:
        lines = (
            "JSON Lines, one object a line, not one JSON document"
            if _is_jsonl(text)
            else f"not JSON ({exc.msg})"
        )
        raise error(f"{path}: line {exc.lineno}: {lines}; expected a {what} file") from None
    if not isinstance(data, expect):
        raise error(
            f"{path}: expected a {what} file (a JSON {_kind(expect())} at the top), got a JSON {_kind(data)}"
        )
    return data


def _kind(value: object) -> str:
    return {dict: "object", list: "list", str: "string", bool: "boolean", type(None): "null"}.get(
        type(value), "number"
    )


def _whole_json_hint(text: str, what: str) -> str:
    """A hint when the file is one JSON document rather than one object a line."""
    try:
        json.loads(text)
    except json.JSONDecodeError:
        return ""
    return f"; the file is one JSON document, not JSON Lines (one {what} a line): is it another kind of file?"


def _is_jsonl(text: str) -> bool:
    lines = [line for line in text.splitlines() if line.strip()]
    try:
        return len(lines) > 1 and all(isinstance(json.loads(line), dict) for line in lines[:3])
    except json.JSONDecodeError:
        return False


def choose_inputs(
    data: Path | None,
    given: Mapping[str, Path | None],
    standard: Mapping[str, str],
    options: Mapping[str, str],
    *,
    data_option: str = "--data",
) -> tuple[dict[str, Path], list[str]]:
    """The file for each input: the explicit option when given, else the standard name inside ``data``.

    Returns (inputs found, a note for each input skipped). An explicit file must exist; a standard name
    missing from ``data`` is only skipped.

    Raises:
        DataFileError: ``data`` is not a folder, an explicit file is missing, or nothing was found at all.
    """
    if data is not None and not data.is_dir():
        raise DataFileError(f"{data_option} {data}: not a folder")
    chosen: dict[str, Path] = {}
    skipped: list[str] = []
    for key, name in standard.items():
        explicit = given.get(key)
        if explicit is not None:
            if not explicit.exists():
                raise DataFileError(f"{options[key]} {explicit}: no such file")
            chosen[key] = explicit
        elif data is not None and (data / name).exists():
            chosen[key] = data / name
        else:
            where = f"no {name} in {data}" if data is not None else "not given"
            skipped.append(f"{key}: {where} ({options[key]} FILE gives it)")
    if not chosen:
        names = ", ".join(options[k] for k in standard)
        where = (
            f"{data} holds none of {', '.join(standard.values())}" if data is not None else "no input given"
        )
        raise DataFileError(f"{where}; give {data_option} DIR or a file with {names}")
    return chosen, skipped


def add_file_options(parser: argparse.ArgumentParser, files: Iterable[tuple[str, str, str]]) -> None:
    """``--OPTION FILE`` arguments (option, dest, help), each overriding the standard name in ``--data``."""
    for option, dest, help_text in files:
        parser.add_argument(
            option,
            dest=dest,
            type=Path,
            default=None,
            metavar="FILE",
            help=f"{help_text} (any name; overrides the one in --data)",
        )
