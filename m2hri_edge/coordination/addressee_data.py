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
    kind: str  # "irc", "two_way" or "named_two_way"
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


def strip_leading_names(text: str, names: Iterable[str]) -> str:
    """``text`` without the ``name:`` / ``name,`` vocatives it opens with (names of the window's speakers)."""
    alternatives = "|".join(re.escape(n) for n in sorted({n for n in names if n}, key=len, reverse=True))
    if not alternatives:
        return text
    out = re.sub(rf"^\s*(?:(?:{alternatives})\s*[:,]\s*)+", "", text, flags=re.I)
    return out or text


def _opens_with(text: str, name: str) -> bool:
    return re.match(rf"^\s*{re.escape(name)}\s*[:,]", text, flags=re.I) is not None


# lines of the three speakers a named two-way item keeps (the two-way evaluation items have 15), and how far
# back in the day's log they are looked for
NAMED_WINDOW = 15
NAMED_LOOKBACK = 100
Logs = Mapping[str, Mapping[int, tuple[str, str]]]  # day -> line number -> (speaker, text)


def _day_and_line(row: Mapping[str, Any]) -> tuple[str, int | None]:
    """An item ``day:N``'s day and line number (None when its id has no number)."""
    day, _, number = str(row.get("id", "")).partition(":")
    return day, int(number) if number.isdigit() else None


def day_logs(rows: Iterable[Mapping[str, Any]]) -> dict[str, dict[int, tuple[str, str]]]:
    """Each day's lines by number, rebuilt from its items: an item ``day:N`` is line N, and its context is
    the lines just before it. Items whose id has no line number add nothing."""
    logs: dict[str, dict[int, tuple[str, str]]] = {}
    for row in rows:
        day, n = _day_and_line(row)
        if n is None:
            continue
        log = logs.setdefault(day, {})
        log[n] = (str(row["speaker"]), str(row["text"]))
        for k, c in enumerate(reversed(row["context"]), start=1):
            log.setdefault(n - k, (str(c["speaker"]), str(c["text"])))
    return logs


def _history(row: Mapping[str, Any], logs: Logs) -> list[tuple[str, str]]:
    """The lines before the reply: from the day's log as far as NAMED_LOOKBACK, else the item's context."""
    day, n = _day_and_line(row)
    log = logs.get(day)
    if log is None or n is None:
        return [(str(c["speaker"]), str(c["text"])) for c in row["context"]]
    return [log[m] for m in range(n - NAMED_LOOKBACK, n) if m in log]


def _named_two_way(row: Mapping[str, Any], logs: Logs) -> tuple[dict[str, Any], bool] | None:
    """One reply that opens by naming its addressee, as a two-candidate item, and whether the addressee is
    the most recent speaker; None when the item does not qualify."""
    speaker, addressee, text = str(row["speaker"]), str(row["addressee"]), str(row["text"])
    history = _history(row, logs)
    if not _opens_with(text, addressee) or all(s != addressee for s, _ in history):
        return None
    recent = [str(c["speaker"]) for c in reversed(row["context"]) if str(c["speaker"]) != speaker]
    others = [s for s in dict.fromkeys(recent) if s != addressee]
    if not others:
        return None
    kept = {speaker, addressee, others[0]}
    names = {s for s, _ in history} | {speaker}
    lines = [(s, strip_leading_names(t, names)) for s, t in history if s in kept]
    reply = strip_leading_names(text, names)
    if reply == text or not reply.strip():
        return None
    item = {
        "id": f"{row.get('id', '')}:named",
        "context": [{"speaker": s, "text": t} for s, t in lines if t.strip()][-NAMED_WINDOW:],
        "speaker": speaker,
        "text": reply,
        "candidates": sorted((addressee, others[0])),
        "addressee": addressee,
    }
    return item, recent[0] == addressee


def named_two_way_rows(rows: Iterable[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Two-candidate items made the way the two-way evaluation set was (Ouchi & Tsuboi 2016, Ubuntu IRC):
    from the replies that open by naming their addressee, with that name and every line's opening vocative
    removed.

    The candidates are the addressee and the most recent other speaker of the window; the context is the
    three speakers' last NAMED_WINDOW lines, looked for in the day's log rebuilt from all ``rows``
    (:func:`day_logs`). Items are kept so that the most recent speaker is the addressee in about half of
    them (a stable hash of the id picks which of the larger side stay), as in that set: the reply's content,
    not recency, must tell them apart. The implicit items' two-way file differs in kind: nobody was named
    there, so what the addressee said last is more often the only thing the reply answers.
    """
    rows = list(rows)
    logs = day_logs(rows)
    made = [m for m in (_named_two_way(r, logs) for r in rows) if m is not None]
    recent = sum(1 for _, is_recent in made if is_recent)
    larger = recent >= len(made) - recent
    small, large = (len(made) - recent, recent) if larger else (recent, len(made) - recent)
    keep = small / large if large else 1.0
    return [
        item
        for item, is_recent in made
        if is_recent != larger or zlib.crc32(item["id"].encode("utf-8")) < keep * 2**32
    ]


def example_from_row(
    row: Mapping[str, Any], kind: str, *, strip: bool = True, context_vocatives: bool = True
) -> Example | None:
    """An example from one item of the addressee format; None when no usable text is left.

    ``context_vocatives`` False removes the ``name:`` each context line opens with, so the model cannot lean
    on a candidate having named the replier (the rule layer's cue; absent from the two-way evaluation set).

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
    if not context_vocatives:
        names = {s for s, _ in context} | {str(row["speaker"])}
        context = [(s, strip_leading_names(t, names)) for s, t in context]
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
    return _day_and_line(row)[0]


def load_training_examples(
    folder: Path, *, named_two_way: bool = False, context_vocatives: bool = True
) -> list[Example]:
    """Every usable example of the training folder (both files), in file order.

    ``named_two_way`` adds the IRC file's replies that named their addressee as two-candidate examples
    (:func:`named_two_way_rows`, kind "named_two_way") after the files' own; ``context_vocatives`` is
    :func:`example_from_row`'s.

    Raises:
        DataError: the folder or a file is missing, or an item is malformed (named with its file and line).
    """
    examples: list[Example] = []
    irc_rows: list[dict[str, Any]] = []
    for kind, path in training_files(folder):
        for n, row in numbered_jsonl(path, "addressee item", error=DataError):
            try:
                ex = example_from_row(row, kind, context_vocatives=context_vocatives)
            except DataError as exc:
                raise DataError(f"{path}: line {n}: {exc}") from None
            if ex is not None:
                examples.append(ex)
            if named_two_way and kind == "irc":
                irc_rows.append(row)
    for row in named_two_way_rows(irc_rows):
        ex = example_from_row(row, "named_two_way", context_vocatives=context_vocatives)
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
