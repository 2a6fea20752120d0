"""One small contract per backend kind.

Each contract is a ``typing.Protocol`` with one or two methods; implementations live in sibling
modules and are created by :mod:`m2hri_edge.backends.factory`, which imports heavy libraries lazily.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol, runtime_checkable

import numpy as np


@dataclass(frozen=True)
class Message:
    """A chat message. ``role`` is "system", "user" or "assistant"."""

    role: str
    content: str

    def to_dict(self) -> dict[str, str]:
        return {"role": self.role, "content": self.content}


@dataclass(frozen=True)
class ChatResult:
    """A chat completion.

    Attributes:
        text: the generated text (JSON text when a schema was given).
        prompt_tokens: tokens in the prompt after any trimming.
        completion_tokens: tokens generated.
        latency_s: wall time of the call.
        first_token_logprobs: when ``top_logprobs`` was asked for, the log-probabilities of the most
            likely tokens at the first generated position, token text -> logprob.
        finish_reason: "stop" or "length" (cut by max_tokens).
    """

    text: str
    prompt_tokens: int = 0
    completion_tokens: int = 0
    latency_s: float = 0.0
    first_token_logprobs: dict[str, float] = field(default_factory=dict)
    finish_reason: str = "stop"


class BackendError(RuntimeError):
    """A backend could not produce an answer (model missing, timeout, crash)."""


@runtime_checkable
class ChatBackend(Protocol):
    """A chat LLM. One instance serves every agent and the coordinator.

    Example:
        >>> backend.chat([Message("user", "Say hi")], schema={"type": "object"}, max_tokens=32)
        ChatResult(text='{"say": "hi"}', ...)
    """

    def chat(
        self,
        messages: Sequence[Message],
        *,
        schema: dict[str, Any] | None = None,
        max_tokens: int = 256,
        temperature: float = 0.0,
        top_logprobs: int = 0,
    ) -> ChatResult:
        """Completes ``messages``; with ``schema`` the output is JSON text valid for it.

        With ``top_logprobs`` > 0 the call is a probe: only the first token is generated and
        ``first_token_logprobs`` holds the most likely first tokens.
        """
        ...

    def count_tokens(self, text: str) -> int:
        """Number of tokens ``text`` takes in this model's vocabulary."""
        ...


@runtime_checkable
class StreamingChat(Protocol):
    """A chat backend that can hand out its reply while it is being generated.

    Optional: the planner streams when the backend has ``stream`` and falls back to ``chat``
    otherwise. Closing the iterator early (``close()``) must stop generation and free the model.

    Example:
        >>> "".join(backend.stream([Message("user", "Say hi")], max_tokens=8))
        'Hi!'
    """

    def stream(
        self,
        messages: Sequence[Message],
        *,
        schema: dict[str, Any] | None = None,
        max_tokens: int = 256,
        temperature: float = 0.0,
    ) -> Iterator[str]:
        """Yields the reply's text in pieces, in order; joined they equal what ``chat`` returns."""
        ...


@runtime_checkable
class PrefillChat(Protocol):
    """A streaming backend that can be handed the beginning of its reply.

    Optional: with it the planner writes the fixed opening of a speech-first policy into the prompt.
    ``prefix`` is evaluated with the prompt in one batch instead of being generated one decode step
    per token, and the model continues it under ``schema`` (prefix and continuation together are one
    document the schema accepts). The first piece yielded is ``prefix`` itself, so the pieces joined
    are the whole reply, as with ``stream``.
    """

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
        """Yields ``prefix``, then the model's continuation of it in pieces.

        ``avoid`` (greedy decoding only): texts the continuation must not copy; the llama.cpp
        backend bans every run of three of their tokens while it decodes (``decoding.AVOID_NGRAM``).
        ``contrast`` and ``guidance`` (greedy decoding only): the same conversation under a
        contrasting prompt, and how strongly to decode away from it (``llama_sampling.Guidance``;
        0 is none).
        """
        ...


@runtime_checkable
class PrefixCache(Protocol):
    """A chat backend that keeps evaluated prompts (KV states) and reuses their longest common prefix.

    Optional: the session calls ``warm`` in idle time with how an agent's next prompt will begin.
    """

    def warm(self, messages: Sequence[Message]) -> None:
        """Evaluates ``messages`` into the cache; a later prompt starting the same way skips that work."""
        ...


@runtime_checkable
class ContrastCache(Protocol):
    """A prefix cache that also keeps persona guidance's contrasting prompt evaluated.

    Optional: with persona guidance on, the session calls ``warm_contrast`` in idle time with how an
    agent's contrasting prompt begins, beside ``PrefixCache.warm`` for its own prompt.
    """

    def warm_contrast(self, messages: Sequence[Message]) -> None:
        """Evaluates the contrasting ``messages`` so the next guided reply reads only what is new."""
        ...


@runtime_checkable
class Embedder(Protocol):
    """A sentence embedder returning L2-normalized float32 rows.

    Example:
        >>> embedder.embed(["hello", "hi"]).shape
        (2, 384)
    """

    model_id: str
    dim: int

    def embed(self, texts: Sequence[str]) -> np.ndarray:
        """Embeds ``texts`` into an array of shape (len(texts), dim)."""
        ...
