"""The first stage of a turn: the user's raw input made safe to process, with what had to be fixed."""

from __future__ import annotations

import re
import unicodedata

_CONTROL = re.compile(r"[\x00-\x08\x0b-\x1f\x7f]")


def clean_input(raw: str | bytes, max_chars: int) -> tuple[str, list[str]]:
    """Makes user input safe to process; returns the text and what had to be fixed.

    Non-UTF-8 bytes are replaced (never dropped silently: a problem is reported), control
    characters removed, and the text cut to ``max_chars``.
    """
    problems: list[str] = []
    if isinstance(raw, bytes):
        try:
            decoded = raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            problems.append(f"input was not valid UTF-8 (byte {exc.start}); invalid bytes replaced")
            decoded = raw.decode("utf-8", errors="replace")
    else:
        decoded = raw
    text = unicodedata.normalize("NFC", decoded)
    if _CONTROL.search(text):
        problems.append("control characters removed from input")
        text = _CONTROL.sub(" ", text)
    text = " ".join(text.split())
    if len(text) > max_chars:
        problems.append(f"input of {len(text)} characters cut to {max_chars}")
        text = text[:max_chars]
    if not text:
        problems.append("empty input: nobody answers")
    return text, problems
