"""Deterministic fakes of the backend contracts, for fast unit tests.

They ship with the package (not only under tests/) so downstream users can test their own
scenarios without a model file.
"""

from __future__ import annotations

import hashlib
import json
import re
import threading
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from m2hri_edge.backends.base import BackendError, ChatResult, Message

Responder = Callable[[Sequence[Message], dict[str, Any] | None], str]


class ReplayChat:
    """Replays canned replies in order, or asks a responder function.

    ``replies`` items are strings (returned as the text) or dicts (dumped as JSON). When the replies
    run out, ``default`` is returned; with ``default=None`` that is a :class:`BackendError`, so a
    test notices an unexpected extra call. Every call is recorded in ``calls``.

    Example:
        >>> chat = ReplayChat(['{"actions": []}'])
        >>> chat.chat([Message("user", "hi")], schema={}).text
        '{"actions": []}'
    """

    def __init__(
        self,
        replies: Iterable[str | dict[str, Any]] = (),
        *,
        responder: Responder | None = None,
        default: str | None = None,
        logprobs: dict[str, float] | None = None,
        chunk_chars: int = 3,
    ) -> None:
        self.chunk_chars = chunk_chars
        self._replies = [r if isinstance(r, str) else json.dumps(r) for r in replies]
        self._responder = responder
        self._default = default
        self._logprobs = dict(logprobs or {})
        self._lock = threading.Lock()
        self.calls: list[dict[str, Any]] = []

    @classmethod
    def from_file(cls, path: str | Path) -> ReplayChat:
        """Reads one reply per JSONL line: either a JSON string or an object with "text"."""
        replies: list[str] = []
        for n, line in enumerate(Path(path).read_text(encoding="utf-8").splitlines(), 1):
            if not line.strip():
                continue
            try:
                item = json.loads(line)
            except json.JSONDecodeError as exc:
                raise BackendError(f"{path}:{n}: not JSON: {exc}") from None
            replies.append(item["text"] if isinstance(item, dict) and "text" in item else json.dumps(item))
        return cls(replies)

    def count_tokens(self, text: str) -> int:
        return len(re.findall(r"\w+|[^\w\s]", text))

    def stream(
        self,
        messages: Sequence[Message],
        *,
        schema: dict[str, Any] | None = None,
        max_tokens: int = 256,
        temperature: float = 0.0,
    ) -> Iterator[str]:
        """The same reply as :meth:`chat`, in pieces of ``chunk_chars`` characters."""
        text = self.chat(messages, schema=schema, max_tokens=max_tokens, temperature=temperature).text
        yield from self._pieces(text)

    def _pieces(self, text: str) -> Iterator[str]:
        """``text`` in pieces of ``chunk_chars`` characters."""
        for i in range(0, len(text), self.chunk_chars):
            yield text[i : i + self.chunk_chars]

    def chat(
        self,
        messages: Sequence[Message],
        *,
        schema: dict[str, Any] | None = None,
        max_tokens: int = 256,
        temperature: float = 0.0,
        top_logprobs: int = 0,
    ) -> ChatResult:
        with self._lock:
            self.calls.append({"messages": list(messages), "schema": schema, "max_tokens": max_tokens,
                               "temperature": temperature})
            if self._responder is not None:
                text = self._responder(messages, schema)
            elif self._replies:
                text = self._replies.pop(0)
            elif self._default is not None:
                text = self._default
            else:
                raise BackendError("ReplayChat: no reply left for this call")
        return ChatResult(
            text=text,
            prompt_tokens=sum(self.count_tokens(m.content) for m in messages),
            completion_tokens=self.count_tokens(text),
            first_token_logprobs=dict(self._logprobs) if top_logprobs else {},
        )


class PrefillReplayChat(ReplayChat):
    """A :class:`ReplayChat` that can be handed the beginning of its reply (``PrefillChat``).

    ``prefilled`` records each prefix it was given.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.prefilled: list[str] = []

    def stream_after(
        self,
        prefix: str,
        messages: Sequence[Message],
        *,
        schema: dict[str, Any] | None = None,
        max_tokens: int = 256,
        temperature: float = 0.0,
        avoid: Sequence[str] = (),
        contrast: Sequence[Message] = (),
        guidance: float = 0.0,
    ) -> Iterator[str]:
        """The scripted reply, which must begin with ``prefix``, in pieces, the prefix first.

        ``avoid``, ``contrast`` and ``guidance`` are recorded with the call (``calls[-1]["avoid"]``,
        ...), not enforced.

        A scripted reply that begins otherwise is an error: a real backend constrained by the same
        prefix could never have written it.
        """
        text = self.chat(messages, schema=schema, max_tokens=max_tokens, temperature=temperature).text
        self.calls[-1].update(avoid=list(avoid), contrast=list(contrast), guidance=guidance)
        if not text.startswith(prefix):
            raise BackendError(f"scripted reply {text[:60]!r} does not begin with the prefix {prefix!r}")
        self.prefilled.append(prefix)
        yield prefix
        yield from self._pieces(text[len(prefix):])


class WarmingReplayChat(ReplayChat):
    """A :class:`ReplayChat` with a prompt cache (``PrefixCache``) that records what it is asked to warm.

    ``warmed`` and ``contrasts`` hold the messages of each ``warm`` and ``warm_contrast`` call, in
    order. With ``release`` (an Event), ``warm`` waits for it first, as a slow evaluation would.

    Example:
        >>> chat = WarmingReplayChat()
        >>> chat.warm([Message("system", "You are Nova.")])
        >>> chat.warmed
        [[Message(role='system', content='You are Nova.')]]
    """

    def __init__(self, *args: Any, release: threading.Event | None = None, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.release = release
        self.warmed: list[list[Message]] = []
        self.contrasts: list[list[Message]] = []

    def warm(self, messages: Sequence[Message]) -> None:
        if self.release is not None:
            self.release.wait(10.0)
        with self._lock:
            self.warmed.append(list(messages))

    def warm_contrast(self, messages: Sequence[Message]) -> None:
        with self._lock:
            self.contrasts.append(list(messages))


class WarmingPrefillChat(WarmingReplayChat, PrefillReplayChat):
    """A :class:`PrefillReplayChat` with the recording prompt cache of :class:`WarmingReplayChat`."""


class HashEmbedder:
    """Bag-of-words embeddings from hashed, lower-cased tokens.

    Similar wording gives similar vectors, which is what unit tests of retrieval and coordination
    need; it knows nothing about meaning.
    """

    def __init__(self, dim: int = 256) -> None:
        self.dim = dim
        self.model_id = f"hash-{dim}"

    def embed(self, texts: Sequence[str]) -> np.ndarray:
        out = np.zeros((len(texts), self.dim), dtype=np.float32)
        for i, text in enumerate(texts):
            for tok in re.findall(r"\w+", text.lower()):
                h = int.from_bytes(hashlib.blake2b(tok.encode(), digest_size=8).digest(), "little")
                out[i, h % self.dim] += 1.0
        norms = np.linalg.norm(out, axis=1, keepdims=True)
        return out / np.maximum(norms, 1e-12)
