"""Decoding inside llama.cpp: the checked greedy sampler and the guide's second context.

The rules themselves (bans on copied runs, word forms, the guidance arithmetic) are model-free, in
:mod:`m2hri_edge.backends.decoding`; here they meet llama.cpp's logits, grammar sampler and contexts.
"""

from __future__ import annotations

import ctypes
import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from m2hri_edge.backends.base import BackendError
from m2hri_edge.backends.decoding import CopyBan, Ngrams, WordForms, guided_logits


def token_pieces(vocab: Any, n_vocab: int) -> list[bytes]:
    """Each token's bytes as llama.cpp prints it, special tokens as nothing (for :class:`WordForms`)."""
    import llama_cpp

    buffer = ctypes.create_string_buffer(256)
    pieces: list[bytes] = []
    for token in range(n_vocab):
        n = llama_cpp.llama_token_to_piece(vocab, token, buffer, len(buffer), 0, False)
        pieces.append(buffer.raw[: max(n, 0)])
    return pieces


def plain_greedy(kwargs: dict[str, Any]) -> bool:
    """Greedy decoding under a grammar with nothing else in the sampler chain (no penalties)."""
    return (kwargs.get("grammar") is not None and kwargs.get("temp") == 0.0
            and kwargs.get("logits_processor") is None and kwargs.get("repeat_penalty", 1.0) == 1.0
            and not kwargs.get("frequency_penalty") and not kwargs.get("presence_penalty")
            and not kwargs.get("mirostat_mode"))


class CheckedGreedy:
    """Greedy sampling under a grammar that asks the grammar about the best token first.

    llama.cpp's grammar sampler tests every token of the vocabulary against the grammar before the
    greedy pick (151k tokens for Qwen), a large share of each step's time. The best unconstrained
    token is usually allowed (the model follows the schema on its own most of the time), and when it
    is, it is also the best allowed token, so it is tested alone.
    Only when the grammar rejects it is the whole vocabulary filtered, as llama.cpp does. The tokens
    chosen are the same as the stock sampler's; only the work differs.

    With ``banned`` (see :func:`~m2hri_edge.backends.decoding.banned_ngrams`, over
    :class:`~m2hri_edge.backends.decoding.WordForms`) it also never writes a token whose form would
    complete one of the given n-grams after the forms accepted so far (its :attr:`ban`, a
    :class:`~m2hri_edge.backends.decoding.CopyBan`).

    With ``guide`` (a :class:`Guidance`) the logits are first pushed away from what the same model
    would write under a contrasting prompt (:func:`~m2hri_edge.backends.decoding.guided_logits`), and
    every accepted token is read by the guide too. Guidance chooses words, not spellings: inside a
    word (the last token left it open and the model's own best token would go on with it) the model's
    own logits decide, and the ban lets that token through (``CopyBan.without_banned``'s ``keep``):
    where both prompts agree on the spelling, their small differences would only pick a wrong piece.

    Implements what ``Llama.generate`` uses of a sampler: ``sample(ctx, idx)`` and ``accept(token)``.
    """

    guide: Guidance | None = None

    def __init__(self, vocab: Any, n_vocab: int, grammar: Any, banned: Ngrams | None = None,
                 forms: WordForms | None = None) -> None:
        import llama_cpp

        self._lib = llama_cpp
        self._grammar = None
        if grammar is not None:
            self._grammar = llama_cpp.llama_sampler_init_grammar(
                vocab, grammar._grammar.encode("utf-8"), grammar._root.encode("utf-8"))
            if not self._grammar:
                raise BackendError("llama.cpp could not build the grammar of the reply schema")
        self.ban = CopyBan(banned or {}, forms)
        self.n_vocab = n_vocab
        self._one = (llama_cpp.llama_token_data * 1)()
        self._all = (llama_cpp.llama_token_data * n_vocab)()
        self._all_view = np.ctypeslib.as_array(self._all)  # structured view: id, logit, p
        self.full_passes = 0  # how often the whole vocabulary had to be filtered (for tests and benches)

    def _filter(self, data: Any, size: int) -> None:
        if not self._grammar:
            return
        lib = self._lib
        array = lib.llama_token_data_array(data=data, size=size, selected=-1, sorted=False)
        lib.llama_sampler_apply(self._grammar, ctypes.byref(array))

    def sample(self, ctx: Any, idx: int = -1) -> int:
        pointer = self._lib.llama_get_logits_ith(ctx.ctx, idx)
        logits = np.ctypeslib.as_array(pointer, shape=(self.n_vocab,))
        own = int(np.argmax(logits))
        inside = (self.guide is not None or self.ban.active) and self.ban.inside_word(own)
        if self.guide is not None and not inside:
            logits = self.guide.apply(logits)
        logits = self.ban.without_banned(logits, keep=own if inside else -1)
        best = int(np.argmax(logits))
        # ctypes converts the Python numbers on assignment; its stubs type the fields as c_int32/c_float
        one = self._one[0]
        one.id, one.logit, one.p = best, float(logits[best]), 0.0  # type: ignore[assignment]
        self._filter(self._one, 1)
        if not math.isinf(self._one[0].logit):
            token = best
        else:
            self.full_passes += 1
            view = self._all_view
            view["id"] = np.arange(self.n_vocab, dtype=view["id"].dtype)
            view["logit"] = logits
            view["p"] = 0.0
            self._filter(self._all, self.n_vocab)
            token = int(view["id"][int(np.argmax(view["logit"]))])
        self.accept(token)
        return token

    def accept(self, token: int) -> None:
        self.ban.accept(token)
        if self._grammar:
            self._lib.llama_sampler_accept(self._grammar, token)
        if self.guide is not None:
            self.guide.read(token)

    def __del__(self) -> None:
        grammar, self._grammar = getattr(self, "_grammar", None), None
        if grammar:
            self._lib.llama_sampler_free(grammar)


def eval_after_kept_prefix(llm: Any, tokens: Sequence[int], then: Sequence[int] = ()) -> None:
    """Evaluates ``tokens`` and then ``then`` in a plain ``Llama``, in one call, keeping the longest
    prefix of ``tokens`` that it already holds.

    The last of ``tokens`` is always evaluated again, so its logits are fresh afterwards.
    """
    kept = 0
    for a, b in zip(llm.input_ids[: llm.n_tokens].tolist(), tokens, strict=False):
        if a != b:
            break
        kept += 1
    kept = min(kept, len(tokens) - 1)
    llm.n_tokens = kept
    llm.eval([*tokens[kept:], *then])


class Guidance:
    """A second llama.cpp context that reads the reply under a contrasting prompt.

    The planner's persona guidance (``planner.persona_guidance``) gives each robot's reply, token by
    token, the same model's logits for the same text under the opposite personality's prompt;
    :func:`~m2hri_edge.backends.decoding.guided_logits` then favours what this robot's character makes
    likely and the opposite character does not. The context is a plain ``Llama`` on the same model
    file (llama.cpp maps the weights, so the two share them in memory) with its own KV cache, which
    keeps the longest common prefix from one reply to the next: one guide per contrasting system
    prompt. ``scale`` is the guidance of the reply being decoded (set by ``LlamaCppChat.stream_after``).
    """

    def __init__(self, llm: Any, plausible: float = 0.1) -> None:
        self._llm = llm
        self.scale = 0.0
        self.plausible = plausible
        self.read_tokens = 0  # tokens read since begin (for tests)

    def begin(self, tokens: Sequence[int]) -> None:
        """Evaluates the contrasting prompt (and reply opening), reusing the prefix kept from before."""
        eval_after_kept_prefix(self._llm, tokens)
        self.read_tokens = 0

    def apply(self, logits: Any) -> Any:
        import llama_cpp

        pointer = llama_cpp.llama_get_logits_ith(self._llm._ctx.ctx, -1)
        contrast = np.ctypeslib.as_array(pointer, shape=(len(logits),))
        return guided_logits(logits, contrast, self.scale, self.plausible)

    def read(self, token: int) -> None:
        self._llm.eval([token])
        self.read_tokens += 1

    def close(self) -> None:
        close = getattr(self._llm, "close", None)
        if close is not None:
            close()

