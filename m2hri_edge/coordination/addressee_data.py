"""Addressee items for the trained addressee model: read, cleaned of names, split for validation.

One example is a reply and, for each candidate, the candidate's last lines in the context (texts only,
no speaker names: the model reads content, the rule layer reads names). No torch here: the runtime
scorer and the evaluation use these readers too.
"""

from __future__ import annotations

import re
import zlib
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from m2hri_edge.datafiles import DataFileError, numbered_jsonl

# the addressee's last lines that the model reads
LINES_PER_CANDIDATE = 6
TRAIN_FILES = ("addressee_irc_train.jsonl.gz", "addressee_2way_train.jsonl.gz")


class DataError(DataFileError):
    """The training data is missing or not in the expected format."""


@dataclass(frozen=True)
class Example:
    """A reply, each candidate's recent lines, and the index of the addressee among the candidates."""

    reply: str
    lines: tuple[tuple[str, ...], ...]  # per candidate, oldest first
    target: int
    kind: str  # "irc" or "two_way"
    group: str  # the day (conversation) it comes from: validation holds out whole days
    explicit: bool = False


def candidate_lines(
    context: Sequence[tuple[str, str]], candidate: str, n: int = LINES_PER_CANDIDATE
) -> tuple[str, ...]:
    """The candidate's last ``n`` non-empty lines of the context, oldest first."""
    own = [t.strip() for s, t in context if s == candidate and t.strip()]
    return tuple(own[-n:])


def strip_names(text: str, names: Iterable[str]) -> str:
    """``text`` without any whole-word mention of ``names`` (and the ``:`` / ``,`` after a leading one)."""
    out = text
    for name in sorted({n for n in names if n}, key=len, reverse=True):
        out = re.sub(rf"(?<![\w-]){re.escape(name)}(?![\w-])\s*[:,]?", " ", out, flags=re.I)
    return re.sub(r"\s+", " ", out).strip()


def example_from_row(row: dict[str, Any], kind: str, *, strip: bool = True) -> Example | None:
    """An example from one item of the addressee format; None when no usable text is left.

    Raises:
        DataError: the row lacks a field or a field has the wrong type.
    """
    try:
        context = [(str(c["speaker"]), str(c["text"])) for c in row["context"]]
        candidates = [str(c) for c in row["candidates"]]
        target = candidates.index(str(row["addressee"]))
        reply = str(row["text"])
        explicit = bool(row.get("explicit", False))
        group = day_of(row)
    except (KeyError, TypeError, AttributeError) as exc:
        raise DataError(
            f"item {row.get('id', '?') if isinstance(row, dict) else '?'!r} lacks {exc}"
        ) from None
    except ValueError:
        raise DataError(f"item {row.get('id', '?')!r}: its addressee is not among its candidates") from None
    if strip:
        reply = strip_names(reply, candidates)
    lines = tuple(candidate_lines(context, c) for c in candidates)
    if not reply or not lines[target]:
        return None
    return Example(reply, lines, target, kind, group, explicit)


def training_files(folder: Path) -> list[tuple[str, Path]]:
    """The training folder's files, each with its kind ("irc", "two_way").

    Raises:
        DataError: ``folder`` is not a folder.
    """
    if not folder.is_dir():
        raise DataError(f"--data {folder} is not a folder")
    return [(kind, folder / name) for name, kind in zip(TRAIN_FILES, ("irc", "two_way"), strict=True)]


def day_of(row: Mapping[str, Any]) -> str:
    """The day an addressee item comes from: its id's part before the first colon (items of one day share
    context lines, so days are what the training and validation parts are split by)."""
    return str(row.get("id", "")).split(":")[0]


def load_training_examples(folder: Path) -> list[Example]:
    """Every usable example of the training folder (both files), in file order.

    Raises:
        DataError: the folder or a file is missing, or an item is malformed (named with its file and line).
    """
    examples: list[Example] = []
    for kind, path in training_files(folder):
        for n, row in numbered_jsonl(path, "addressee item", error=DataError):
            try:
                ex = example_from_row(row, kind)
            except DataError as exc:
                raise DataError(f"{path}: line {n}: {exc}") from None
            if ex is not None:
                examples.append(ex)
    if not examples:
        raise DataError(f"{folder}: no usable items in {', '.join(TRAIN_FILES)}")
    return examples


def is_validation(group: str, share: float = 0.1) -> bool:
    """Whether a day belongs to the validation part: a stable hash of its name, about ``share`` of days."""
    return zlib.crc32(group.encode("utf-8")) % 1000 < share * 1000


def split(examples: Sequence[Example], share: float = 0.1) -> tuple[list[Example], list[Example]]:
    """(train, validation), whole days apart; a set with one day only keeps ``share`` of its items back."""
    groups = {e.group for e in examples}
    if len(groups) > 1:
        val = [e for e in examples if is_validation(e.group, share)]
        if val and len(val) < len(examples):
            return [e for e in examples if not is_validation(e.group, share)], val
    cut = max(1, int(len(examples) * (1 - share)))
    return list(examples[:cut]), list(examples[cut:])
