"""Reading a policy while the model is still writing it.

The planner's grammar makes the model write ``{"actions": [{...}, {...}]}`` with each object's
``"do"`` first. :class:`PolicyStream` is fed the text as it arrives and hands out every action
object the moment its closing brace is written, so the first action can be validated and executed
while the rest is still being generated. A long ``speak`` is split once: its first sentence comes
out as soon as that sentence ends, and the rest when the object closes.

Only complete, well-formed objects come out; what the stream is in the middle of when it ends (a
reply cut by ``max_tokens``) is never handed out. Neither is the unfinished last sentence of a speech
that the schema's length cap cut off ("... new skills. It"): see :func:`without_cut_sentence`.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

_SENTENCE_END = ".!?"
_MIN_FIRST_SENTENCE_WORDS = 2  # "Oh." alone is not worth a separate utterance; "Hello, Alex!" is


def without_cut_sentence(text: str, max_chars: int) -> str:
    """``text`` without the sentence the length cap ``max_chars`` cut off in the middle.

    The schema's grammar stops a speech at ``max_chars`` characters wherever it is; said aloud, the
    fragment after the last complete sentence is a word or two that mean nothing. Speech shorter than
    the cap, or ending in a sentence's punctuation, comes back unchanged. A speech that is one cut
    sentence keeps its whole words (the last one may be cut): silence would say less than most of a
    sentence.
    """
    if len(text) < max_chars or text.rstrip()[-1:] in tuple(_SENTENCE_END):
        return text
    ends = [i for i, ch in enumerate(text) if ch in _SENTENCE_END]
    if ends:
        return text[: ends[-1] + 1]
    return text[: text.rfind(" ")].rstrip(" ,;:") if " " in text.strip() else text


@dataclass(frozen=True)
class Piece:
    """One action object, or the first sentence(s) of a speak action still being written."""

    item: dict[str, Any]
    partial: bool = False


class PolicyStream:
    """Incremental reader of the planner's JSON policy.

    Example:
        >>> s = PolicyStream()
        >>> list(s.feed('{"actions": [{"do": "gesture", "name": "nod"}, '))
        [Piece(item={'do': 'gesture', 'name': 'nod'}, partial=False)]
    """

    def __init__(self, split_speech: bool = True, max_chars: int | None = None) -> None:
        self.split_speech = split_speech
        self.max_chars = max_chars  # the schema's cap on a speech (None: no cut sentences dropped)
        self.text = ""
        self._depth = 0
        self._in_string = False
        self._escape = False
        self._string_start = 0
        self._value_position = False  # inside an action object, after a ':' (else a key comes next)
        self._key = ""
        self._object_start: int | None = None
        self._speak = False
        self._speech_start: int | None = None  # index of the first character of a speak text
        self._said_up_to: int | None = None  # end of the part of that text already handed out

    def feed(self, chunk: str) -> Iterator[Piece]:
        """Consumes ``chunk`` and yields the pieces it completes, in order."""
        base = len(self.text)
        self.text += chunk
        for offset, ch in enumerate(chunk):
            piece = self._step(base + offset, ch)
            if piece is not None:
                yield piece

    def _step(self, i: int, ch: str) -> Piece | None:
        if self._in_string:
            return self._string_char(i, ch)
        if ch == '"':
            self._in_string = True
            self._string_start = i + 1
            if self._depth == 3 and self._value_position and self._key == "text" and self._speak:
                self._speech_start = i + 1
        elif ch in "{[":
            self._depth += 1
            if ch == "{" and self._depth == 3:
                self._object_start = i
                self._speak = False
                self._value_position = False
                self._speech_start = self._said_up_to = None
        elif ch in "}]":
            self._depth -= 1
            if ch == "}" and self._depth == 2 and self._object_start is not None:
                return self._close_object(i)
        elif self._depth == 3:
            if ch == ":":
                self._value_position = True
            elif ch == ",":
                self._value_position = False
        return None

    def _string_char(self, i: int, ch: str) -> Piece | None:
        if self._escape:
            self._escape = False
            return None
        if ch == "\\":
            self._escape = True
            return None
        if ch != '"':
            if (ch == " " and self._speech_start is not None and self._said_up_to is None
                    and self.split_speech):
                return self._first_sentence(i)
            return None
        self._in_string = False
        if self._depth == 3:
            raw = self.text[self._string_start : i]
            if not self._value_position:
                self._key = _decode(raw) or ""
            elif self._key == "do":
                self._speak = _decode(raw) == "speak"
        if self._said_up_to is None:
            self._speech_start = None  # a speech said whole, at its object's close
        return None

    def _first_sentence(self, i: int) -> Piece | None:
        start = self._speech_start
        assert start is not None
        raw = self.text[start:i]
        if not raw or raw[-1] not in _SENTENCE_END or len(raw.split()) < _MIN_FIRST_SENTENCE_WORDS:
            return None
        sentence = _decode(raw)
        if sentence is None:
            return None
        self._said_up_to = i
        return Piece({"do": "speak", "text": sentence.strip()}, partial=True)

    def _close_object(self, i: int) -> Piece | None:
        start, self._object_start = self._object_start, None
        try:
            item = json.loads(self.text[start : i + 1])
        except json.JSONDecodeError:
            return None
        if not isinstance(item, dict):
            return None
        if item.get("do") != "speak" or not isinstance(item.get("text"), str):
            return Piece(item)
        text = item["text"]
        if self.max_chars is not None:
            text = without_cut_sentence(text, self.max_chars)
        if self._said_up_to is not None:
            # the first sentence went out already; JSON escapes never straddle the split (a space)
            first = _decode(self.text[self._speech_start : self._said_up_to]) or ""
            self._speech_start = self._said_up_to = None
            text = text[len(first) :]
        text = text.strip()
        return Piece({**item, "text": text}) if text else None


def _decode(raw: str) -> str | None:
    try:
        value = json.loads(f'"{raw}"')
    except json.JSONDecodeError:
        return None
    return value if isinstance(value, str) else None
