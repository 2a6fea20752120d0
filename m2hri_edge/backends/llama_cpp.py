"""The llama.cpp chat backend (llama-cpp-python), shared by every agent and the coordinator."""

from __future__ import annotations

import ctypes
import json
import logging
import math
import re
import time
import unicodedata
from collections import OrderedDict
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from m2hri_edge.backends.base import BackendError, ChatResult, Message
from m2hri_edge.backends.model_lock import ModelLock

log = logging.getLogger(__name__)


def _compact_state_cache(capacity_bytes: int) -> Any:
    """A RAM cache of KV states, keyed by token prefix, that stays within its capacity.

    llama-cpp-python's ``LlamaRAMCache`` stores, with every state, a copy of the logits of up to
    ``n_batch`` positions (about 150 MB for Qwen's 151k vocabulary) and does not count them against
    its capacity, so memory grows by that much per cached turn. With ``logits_all=False`` those
    logits are never read back; one row is kept (``load_state`` broadcasts it).
    """
    from llama_cpp import LlamaRAMCache

    class CompactRAMCache(LlamaRAMCache):
        def __setitem__(self, key: Any, value: Any) -> None:
            value.scores = value.scores[-1:].copy()
            super().__setitem__(key, value)

    return CompactRAMCache(capacity_bytes=capacity_bytes)


def _llama_class() -> Any:
    """``llama_cpp.Llama`` whose next sampler starts with its grammar advanced over given tokens.

    llama.cpp's grammar sampler only sees the tokens it samples. A reply whose opening is written
    into the prompt (:meth:`LlamaCppChat.stream_after`) must first walk the grammar over that
    opening, or the grammar would demand it again. ``generate`` builds a fresh sampler per call,
    right before sampling, so the tokens are accepted there.
    """
    from m2hri_edge.cpu_features import ensure_build_fits

    ensure_build_fits()  # a build for another CPU would die with SIGILL on the first load
    from llama_cpp import Llama

    class _Llama(Llama):
        accept_first: list[int] = []
        checked_greedy = True
        banned: Ngrams = {}  # the next sampler's banned continuations, in word forms (see CheckedGreedy)
        guide: Guidance | None = None  # the next sampler's contrast (see CheckedGreedy)
        _forms: WordForms | None = None

        @property
        def word_forms(self) -> WordForms:
            if self._forms is None:
                self._forms = WordForms(self._model.vocab, self._n_vocab)
            return self._forms

        def _init_sampler(self, *args: Any, **kwargs: Any) -> Any:
            banned, self.banned = self.banned, {}
            guide, self.guide = self.guide, None
            if banned or guide is not None or (self.checked_greedy and _plain_greedy(kwargs)):
                sampler: Any = CheckedGreedy(self._model.vocab, self._n_vocab, kwargs.get("grammar"), banned,
                                             self.word_forms if banned or guide is not None else None)
            else:
                sampler = super()._init_sampler(*args, **kwargs)
            pending, self.accept_first = self.accept_first, []
            for token in pending:
                sampler.accept(token)
            # after the opening: the guide has read it with its own prompt already
            sampler.guide = guide
            return sampler

    return _Llama


# (n - 1) tokens -> the tokens that may not follow them
Ngrams = dict[tuple[int, ...], set[int]]
# a reply asked not to copy given texts may repeat no run of this many of their tokens
AVOID_NGRAM = 3


# llama-cpp-python's JSON-schema converter lets a JSON string hold raw control characters (its issue
# #1259), so a model could write a newline into a reply's text, which is not JSON
_LOOSE_CHAR = r'char ::= [^"\\] |'
_STRICT_CHAR = r'char ::= [^"\\\x7F\x00-\x1F] |'


def schema_gbnf(schema: dict[str, Any]) -> str:
    """The GBNF grammar of a JSON schema, whose strings cannot hold control characters."""
    from llama_cpp.llama_grammar import json_schema_to_gbnf

    text = json_schema_to_gbnf(json.dumps(schema))
    lines = text.splitlines()
    for i, line in enumerate(lines):
        if line.startswith("char ::= ") and not line.startswith(_STRICT_CHAR):
            if not line.startswith(_LOOSE_CHAR):
                raise BackendError(f"llama-cpp-python's JSON string rule changed, check it: {line[:80]}")
            lines[i] = _STRICT_CHAR + line[len(_LOOSE_CHAR):]
    return "\n".join(lines) + "\n"


def schema_grammar(schema: dict[str, Any]) -> Any:
    """A ``LlamaGrammar`` for a JSON schema (see :func:`schema_gbnf`)."""
    from llama_cpp import LlamaGrammar

    return LlamaGrammar.from_string(schema_gbnf(schema), verbose=False)


def banned_ngrams(token_lists: Sequence[Sequence[int]], n: int = AVOID_NGRAM) -> Ngrams:
    """Every run of ``n`` tokens in ``token_lists``, as its first n - 1 tokens -> the banned n-th."""
    banned: Ngrams = {}
    for tokens in token_lists:
        for i in range(len(tokens) - n + 1):
            banned.setdefault(tuple(tokens[i : i + n - 1]), set()).add(tokens[i + n - 1])
    return banned


class WordForms:
    """Each token's word form: tokens whose text differs only in case, surrounding whitespace and
    underscores, and the kind of apostrophe (" two", "two", "Two", "_two"; "'t", "’t") share one, so
    a ban on a run of forms bans every spelling of it.

    Banned token by token, a copied run comes back as the same words in other tokens ("Twohours per
    podcastepisode"). Tokens that print nothing but
    whitespace (or nothing, as special tokens do) have :data:`BLANK` and are skipped in runs.

    It also knows where words are split: :attr:`joins` (the token's text starts with a letter, digit or
    apostrophe, so it glues onto a word before it) and :attr:`open_end` (its text ends with one, so
    the next token may continue the word). A token whose bytes are not whole UTF-8 characters is
    both: it is inside a character. And :meth:`dodges` gives the fragments a word may be begun with
    ("ir" + "ons" for "iron"), the way round a ban on a word where it begins.
    """

    BLANK = 0
    # a banned word shorter than this has no fragments banned with it, and a fragment is shorter
    MIN_DODGED = 4

    def __init__(self, vocab: Any, n_vocab: int) -> None:
        import llama_cpp
        import numpy as np

        buffer = ctypes.create_string_buffer(256)
        ids: dict[bytes, int] = {b"": self.BLANK}
        forms = np.empty(n_vocab, np.int32)
        foreign = np.zeros(n_vocab, bool)
        joins = np.zeros(n_vocab, bool)
        open_end = np.zeros(n_vocab, bool)
        for token in range(n_vocab):
            n = llama_cpp.llama_token_to_piece(vocab, token, buffer, len(buffer), 0, False)
            piece = buffer.raw[: max(n, 0)]
            joins[token], open_end[token] = _word_edges(piece)
            # a typographic apostrophe, or an underscore that glues words ("bus_routes"), leaves the word the same
            form = (piece.strip().strip(b"_").strip().lower()
                    .replace(b"\xe2\x80\x99", b"'").replace(b"\xe2\x80\x98", b"'"))
            forms[token] = ids.setdefault(form, len(ids))
            foreign[token] = _foreign(piece)
        self.forms = forms
        # tokens with letters of another alphabet, or bytes of a split character: a banned copy's other way out
        self.foreign = foreign
        self.joins = joins
        self.open_end = open_end
        self._order = np.argsort(forms, kind="stable")
        self._starts = np.searchsorted(forms[self._order], np.arange(len(ids) + 1))
        self._text = list(ids)  # form -> its text (ids are handed out in insertion order)
        self._ids = ids
        self._dodges: dict[int, Any] = {}

    def of(self, tokens: Sequence[int]) -> list[int]:
        """The forms of a token sequence, blanks left out."""
        return [f for f in (int(self.forms[t]) for t in tokens) if f != self.BLANK]

    def tokens(self, form: int) -> Any:
        """Every token id of one form."""
        return self._order[self._starts[form] : self._starts[form + 1]]

    def dodges(self, form: int) -> Any:
        """The tokens that would begin ``form``'s word as a fragment, where a ban forbids it: its first
        two or three letters ("ir", "iro" for "iron"), for a form of at least :data:`MIN_DODGED`
        characters that begins with a letter; none otherwise. Longer beginnings are words of their
        own ("enjoy" of "enjoys") and stay allowed, as do longer words ("ironic")."""
        import numpy as np

        if form not in self._dodges:
            text = self._text[form]
            found: list[Any] = []
            if len(text) >= self.MIN_DODGED and text[:1].isalpha():
                found = [
                    self.tokens(self._ids[text[:n]])
                    for n in range(2, self.MIN_DODGED)
                    if text[:n] in self._ids
                ]
            self._dodges[form] = np.concatenate(found) if found else np.empty(0, np.int64)
        return self._dodges[form]


def _word_edges(piece: bytes) -> tuple[bool, bool]:
    """Whether a token's text would continue a word before it, and whether a word may go on after it."""
    try:
        text = piece.decode("utf-8")
    except UnicodeDecodeError:
        return bool(piece), bool(piece)  # part of a character split over tokens

    def wordish(ch: str) -> bool:
        return ch.isalnum() or ch in "'\u2019"

    return bool(text) and wordish(text[0]), bool(text) and wordish(text[-1])


def _foreign(piece: bytes) -> bool:
    """True for a token that is not Latin-script text: a letter of another script, or undecodable bytes."""
    try:
        text = piece.decode("utf-8")
    except UnicodeDecodeError:
        return True
    return any(ch.isalpha() and not unicodedata.name(ch, "").startswith("LATIN") for ch in text)


def _plain_greedy(kwargs: dict[str, Any]) -> bool:
    """Greedy decoding under a grammar with nothing else in the sampler chain (no penalties)."""
    return (kwargs.get("grammar") is not None and kwargs.get("temp") == 0.0
            and kwargs.get("logits_processor") is None and kwargs.get("repeat_penalty", 1.0) == 1.0
            and not kwargs.get("frequency_penalty") and not kwargs.get("presence_penalty")
            and not kwargs.get("mirostat_mode"))


class CheckedGreedy:
    """Greedy sampling under a grammar that asks the grammar about the best token first.

    llama.cpp's grammar sampler tests every token of the vocabulary against the grammar before the
    greedy pick (151k tokens for Qwen), a large share of each step's time. The best unconstrained token is usually allowed (the model follows the schema on its own
    most of the time), and when it is, it is also the best allowed token, so it is tested alone.
    Only when the grammar rejects it is the whole vocabulary filtered, as llama.cpp does. The tokens
    chosen are the same as the stock sampler's; only the work differs.

    With ``banned`` (see :func:`banned_ngrams`, over :class:`WordForms`) it also never writes a token
    whose form would complete one of the given n-grams after the forms accepted so far: a reply asked
    not to copy a line cannot copy any run of ``n`` of its words' tokens, in any case or spacing,
    whatever the model prefers.

    With ``guide`` (a :class:`Guidance`) the logits are first pushed away from what the same model
    would write under a contrasting prompt (:func:`guided_logits`), and every accepted token is read
    by the guide too. Guidance chooses words, not spellings: inside a word (the last token left it
    open and the model's own best token would go on with it) the model's own logits decide, and the
    ban lets that token through (:meth:`without_banned`): where both prompts agree on the spelling,
    their small differences would only pick a wrong piece.

    Implements what ``Llama.generate`` uses of a sampler: ``sample(ctx, idx)`` and ``accept(token)``.
    """

    guide: Guidance | None = None

    def __init__(self, vocab: Any, n_vocab: int, grammar: Any, banned: Ngrams | None = None,
                 forms: WordForms | None = None) -> None:
        import llama_cpp
        import numpy as np

        self._lib = llama_cpp
        self._grammar = None
        if grammar is not None:
            self._grammar = llama_cpp.llama_sampler_init_grammar(
                vocab, grammar._grammar.encode("utf-8"), grammar._root.encode("utf-8"))
            if not self._grammar:
                raise BackendError("llama.cpp could not build the grammar of the reply schema")
        self.banned = banned or {}
        if self.banned and forms is None:
            raise ValueError("banned n-grams are in word forms: pass the vocabulary's WordForms")
        self._forms = forms
        self._key = len(next(iter(self.banned))) if self.banned else 0
        self._history: list[int] = []
        self._last = -1  # the last token accepted (-1: none yet)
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
        import numpy as np

        pointer = self._lib.llama_get_logits_ith(ctx.ctx, idx)
        logits = np.ctypeslib.as_array(pointer, shape=(self.n_vocab,))
        own = int(np.argmax(logits))
        inside = (self.guide is not None or bool(self._key)) and self.inside_word(own)
        if self.guide is not None and not inside:
            logits = self.guide.apply(logits)
        logits = self.without_banned(logits, keep=own if inside else -1)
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

    def inside_word(self, token: int) -> bool:
        """Whether the last token left a word open and ``token`` (the model's own best) would continue it."""
        if self._forms is None:
            raise ValueError(
                "guidance keeps to the model's spelling in word forms: pass the vocabulary's WordForms"
            )
        forms = self._forms
        return self._last >= 0 and bool(forms.open_end[self._last]) and bool(forms.joins[token])

    def without_banned(self, logits: Any, keep: int = -1) -> Any:
        """``logits``, or with a ban a copy with -inf for every token that would complete a banned run
        and for every token of another alphabet (:attr:`WordForms.foreign`), the ban's other way out.

        ``keep``: a token the run ban leaves alone, the model's own best one inside a word (see
        :meth:`inside_word`): banned there, the model misspells the word to get round the ban, so the
        word is finished as the model spells it; the next word of a copied run is still banned.

        Where a banned word begins, the fragments it could be begun with are banned with it
        (:meth:`WordForms.dodges`), so " iron" banned cannot come back as " ir" + "ons".
        """
        import numpy as np

        if not self._key:
            return logits
        assert self._forms is not None
        logits = np.array(logits, dtype=np.float32)
        kept = float(logits[keep]) if keep >= 0 else 0.0
        for form in self.banned.get(tuple(self._history[-self._key:]), ()):
            logits[self._forms.tokens(form)] = -np.inf
            logits[self._forms.dodges(form)] = -np.inf
        if keep >= 0:
            logits[keep] = kept
        logits[self._forms.foreign] = -np.inf
        return logits

    def accept(self, token: int) -> None:
        self._last = token
        if self._key and self._forms is not None:
            self._history.extend(self._forms.of([token]))
        if self._grammar:
            self._lib.llama_sampler_accept(self._grammar, token)
        if self.guide is not None:
            self.guide.read(token)

    def __del__(self) -> None:
        grammar, self._grammar = getattr(self, "_grammar", None), None
        if grammar:
            self._lib.llama_sampler_free(grammar)


def guided_logits(logits: Any, contrast: Any, scale: float, plausible: float = 0.1) -> Any:
    """Contrastive guidance: log p + scale x (log p - log q), over the plausible tokens only.

    ``logits`` are the model's under its own prompt (p), ``contrast`` the same model's for the same
    text so far under a contrasting prompt (q). Tokens the prompt makes likelier than the contrast
    does gain, tokens the contrast prefers lose; with ``scale`` 0, or the same logits twice, the
    order of the tokens is unchanged. Only tokens with p at least ``plausible`` x the best p may be
    chosen: a token both prompts find unlikely can have a large ratio and would otherwise win
    (the plausibility constraint of contrastive decoding, Li et al. 2023).
    """
    import numpy as np

    p = np.asarray(logits, dtype=np.float32)
    q = np.asarray(contrast, dtype=np.float32)
    log_p = p - np.logaddexp.reduce(p)
    log_q = q - np.logaddexp.reduce(q)
    out = log_p + scale * (log_p - log_q)
    # below every plausible token, in the model's own order: what the grammar allows is still chosen
    # when it allows no plausible token
    implausible = log_p < log_p.max() + math.log(plausible)
    out[implausible] = log_p[implausible] - 1e4
    return out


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
    :func:`guided_logits` then favours what this robot's character makes likely and the opposite
    character does not. The context is a plain ``Llama`` on the same model file (llama.cpp maps the
    weights, so the two share them in memory) with its own KV cache, which keeps the longest common
    prefix from one reply to the next: one guide per contrasting system prompt. ``scale`` is the
    guidance of the reply being decoded (set by :meth:`LlamaCppChat.stream_after`).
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
        import numpy as np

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


def _avoid_forms(texts: Sequence[str]) -> list[str]:
    """Each text whole and each of its sentences alone: a sentence begins with a different token
    after a space than at the start of a text."""
    forms: list[str] = []
    for text in texts:
        forms.append(text)
        forms.extend(s.strip() for s in re.findall(r"[^.!?]+[.!?]*", text)[1:] if s.strip())
    return forms


def _pieces(chunks: Any, text_of: Any) -> Iterator[str]:
    """The non-empty text pieces of a llama-cpp-python stream; closing this closes (stops) the stream."""
    try:
        for chunk in chunks:
            piece = text_of(chunk["choices"][0])
            if piece:
                yield piece
    finally:
        chunks.close()


class LlamaCppChat:
    """One quantized GGUF model behind a lock.

    A ``Llama`` object used from two threads errors or freezes (llama-cpp-python #471, #1995), and
    one copy per agent would multiply memory, so every caller goes through this single instance and
    ``chat`` is serialized. Prompts sharing a prefix with the previous call reuse its KV cache.

    Example:
        >>> llm = LlamaCppChat("models/qwen2.5-coder-0.5b-instruct-q4_k_m.gguf", n_threads=2)
        >>> llm.chat([Message("user", "Say hi")], max_tokens=8).text
    """

    def __init__(
        self,
        model_path: str | Path,
        *,
        n_ctx: int = 2048,
        n_threads: int = 2,
        n_batch: int = 256,
        seed: int = 0,
        prompt_cache_mb: int = 0,
        state_dir: str | Path | None = None,
        checked_greedy: bool = True,
    ) -> None:
        try:
            Llama = _llama_class()
        except ImportError as exc:  # pragma: no cover - depends on the environment
            raise BackendError(
                "llama-cpp-python is not installed; run scripts/setup.sh "
                "(it builds it with the CPU flags it needs)"
            ) from exc
        path = Path(model_path)
        if not path.is_file():
            raise BackendError(f"chat model file not found: {path}")
        self.model_path = path
        self.n_ctx = n_ctx
        self._context_args: dict[str, Any] = {
            "n_ctx": n_ctx,
            "n_threads": n_threads,
            "n_threads_batch": n_threads,
            "n_batch": n_batch,
            "seed": seed,
            "logits_all": False,
            "verbose": False,
        }
        # contrasting system prompt -> its guide (persona guidance), the most recently used last
        self._guides: OrderedDict[str, Guidance] = OrderedDict()
        # the planner's calls go before the memory controller's background writes (model_lock.py)
        self._lock = ModelLock()
        self._llm = Llama(model_path=str(path), **self._context_args)
        self._llm.checked_greedy = checked_greedy
        if prompt_cache_mb > 0:
            self._llm.set_cache(_compact_state_cache(prompt_cache_mb << 20))
        self._formatter: Any = None
        # evaluated system prompts on disk (kv_states.py), so the next process starts warm
        self._states = None
        if state_dir and prompt_cache_mb > 0:
            import llama_cpp

            from m2hri_edge.backends.kv_states import StateFiles

            self._states = StateFiles(
                state_dir, path, n_ctx=n_ctx, n_batch=n_batch, build=llama_cpp.__version__
            )

    def _first_position_logprobs(self, k: int) -> dict[str, float]:
        import numpy as np

        logits = np.ctypeslib.as_array(self._llm._ctx.get_logits(), shape=(self._llm.n_vocab(),)).astype(
            np.float64
        )
        top = logits.max()
        logprobs = logits - (top + math.log(float(np.exp(logits - top).sum())))
        out: dict[str, float] = {}
        for idx in np.argsort(-logprobs)[:k]:
            token = self._llm.detokenize([int(idx)]).decode("utf-8", errors="replace")
            # several token ids can print the same; their probabilities add up
            out[token] = (
                float(np.logaddexp(out[token], logprobs[idx])) if token in out else float(logprobs[idx])
            )
        return out

    def count_tokens(self, text: str) -> int:
        with self._lock:
            return len(
                self._llm.tokenize(text.encode("utf-8", errors="replace"), add_bos=False, special=True)
            )

    @staticmethod
    def _request(messages: Sequence[Message], schema: dict[str, Any] | None, max_tokens: int,
                 temperature: float) -> dict[str, Any]:
        kwargs: dict[str, Any] = {
            "messages": [m.to_dict() for m in messages],
            "max_tokens": max_tokens,
            "temperature": temperature,
            "top_k": 1 if temperature == 0.0 else 40,
        }
        if schema is not None:
            kwargs["grammar"] = schema_grammar(schema)  # not response_format: see schema_gbnf
        return kwargs

    def stream(
        self,
        messages: Sequence[Message],
        *,
        schema: dict[str, Any] | None = None,
        max_tokens: int = 256,
        temperature: float = 0.0,
    ) -> Iterator[str]:
        """Yields the reply token by token; the model stays locked until the iterator ends or is closed."""
        kwargs = self._request(messages, schema, max_tokens, temperature)
        with self._lock:
            try:
                chunks = self._llm.create_chat_completion(**kwargs, stream=True)
                yield from _pieces(chunks, lambda choice: choice.get("delta", {}).get("content"))
            except ValueError as exc:
                raise BackendError(f"llama.cpp refused the request: {exc}") from exc

    def _render(self, messages: Sequence[Message]) -> tuple[list[int], Any]:
        """The prompt tokens ``create_chat_completion`` would evaluate for ``messages``, and the
        formatter's answer (stop strings, stopping criteria): the same tokens, so KV states cached by
        either path serve the other."""
        from llama_cpp import llama_chat_format

        if self._formatter is None:
            template = self._llm.metadata.get("tokenizer.chat_template")
            if not template:
                raise BackendError(f"{self.model_path.name} has no chat template to continue a reply in")
            llm = self._llm
            eos, bos = llm.token_eos(), llm.token_bos()
            # the same arguments llama-cpp-python gives the model's own template handler
            self._formatter = llama_chat_format.Jinja2ChatFormatter(
                template=template,
                eos_token=llm._model.token_get_text(eos) if eos != -1 else "",
                bos_token=llm._model.token_get_text(bos) if bos != -1 else "",
                stop_token_ids=[eos],
            )
        rendered = self._formatter(messages=[m.to_dict() for m in messages])
        tokens = self._llm.tokenize(
            rendered.prompt.encode("utf-8"), add_bos=not rendered.added_special, special=True
        )
        return tokens, rendered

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
        """Yields ``prefix``, then the model's continuation of it (see ``PrefillChat``).

        The prefix's tokens follow the rendered prompt and are evaluated with it; the schema's grammar
        is walked over them before the first token is sampled. The prefix must be a beginning the
        schema's grammar accepts (llama.cpp aborts the process on a token its grammar rejects), which
        is why only fixed, tested openings are passed here.

        ``avoid``: texts the continuation may not copy any run of :data:`AVOID_NGRAM` tokens from
        (greedy decoding only). Each text is tokenized whole and sentence by sentence, so a copy
        that starts mid-line is caught as well as one that starts at a sentence.

        ``contrast`` and ``guidance`` (greedy decoding only): the same conversation under a contrasting
        system prompt, and how strongly the continuation is pushed away from what the model would
        write there (:func:`guided_logits`; 0 is no guidance). See :class:`Guidance`. A contrast equal
        to ``messages`` is no guidance either: the reply is the unguided one, on every build.
        """
        if avoid and temperature != 0.0:
            raise ValueError("avoid is enforced by greedy decoding; pass temperature=0.0 with it")
        guided = bool(contrast) and guidance > 0.0
        if guided and temperature != 0.0:
            raise ValueError("guidance is applied to greedy decoding; pass temperature=0.0 with it")
        # a contrast equal to the prompt is no guidance; computed, it would only add the rounding
        # differences of two contexts, which flip near-ties on some instruction sets (AVX2)
        guided = guided and list(contrast) != list(messages)
        grammar = schema_grammar(schema) if schema is not None else None
        with self._lock:
            prompt, rendered = self._render(messages)
            opening = self._llm.tokenize(prefix.encode("utf-8"), add_bos=False, special=False)
            stop = (
                rendered.stop if isinstance(rendered.stop, list) else [rendered.stop] if rendered.stop else []
            )
            try:
                if avoid:
                    forms = self._llm.word_forms
                    self._llm.banned = banned_ngrams(
                        [forms.of(self._llm.tokenize(t.encode("utf-8"), add_bos=False, special=False))
                         for t in _avoid_forms(avoid)])
                if guided:
                    guide = self._guide(contrast[0].content if contrast else "")
                    guide.begin(self._render(contrast)[0] + opening)
                    guide.scale = guidance
                    self._llm.guide = guide
                self._llm.accept_first = (list(opening) if grammar is not None or self._llm.banned or guided
                                          else [])
                chunks = self._llm.create_completion(
                    prompt=prompt + opening,
                    grammar=grammar,
                    stream=True,
                    max_tokens=max_tokens,
                    temperature=temperature,
                    top_k=1 if temperature == 0.0 else 40,
                    stop=stop,
                    stopping_criteria=rendered.stopping_criteria,
                )
                yield prefix
                yield from _pieces(chunks, lambda choice: choice.get("text"))
            except ValueError as exc:
                raise BackendError(f"llama.cpp refused the request: {exc}") from exc
            finally:
                self._llm.accept_first = []
                self._llm.banned = {}
                self._llm.guide = None

    def warm_contrast(self, messages: Sequence[Message]) -> None:
        """Evaluates how a contrasting prompt begins into its guide (see :class:`Guidance`), so that
        persona guidance on the next turn only reads what is new (``PrefixCache.warm``'s counterpart)."""
        if not messages:
            return
        with self._lock:
            guide = self._guide(messages[0].content)
            guide.begin(self._render(messages)[0])

    # one guide per robot in a two-robot session; a third contrast replaces the least recently used
    MAX_GUIDES = 2

    def _guide(self, key: str) -> Guidance:
        """The guide of one contrasting system prompt (a second context on the same model file)."""
        from llama_cpp import Llama

        guide = self._guides.pop(key, None)
        if guide is None:
            if len(self._guides) >= self.MAX_GUIDES:
                _, old = self._guides.popitem(last=False)
                old.close()
            guide = Guidance(Llama(model_path=str(self.model_path), **self._context_args))
        self._guides[key] = guide
        return guide

    def warm(self, messages: Sequence[Message]) -> None:
        """Evaluates ``messages`` into the KV-state cache (nothing to do without one).

        llama-cpp-python restores the cached state with the longest common token prefix and truncates
        it there, so the template tokens that end this prompt cost nothing later. A system prompt on
        its own (the start-up warm-up) is also kept on disk with ``state_dir``, and read back from there
        by the next process instead of being evaluated again.
        """
        with self._lock:
            # the avoid ban's token forms (a fraction of a second for Qwen's 151k tokens): built in the
            # session's background warm-up, not on the first echo's regeneration nor for every backend
            _ = self._llm.word_forms
        if self._llm.cache is None:
            return
        # only a system prompt on its own is the same from one process to the next
        states = self._states if len(messages) == 1 else None
        with self._lock:
            tokens = self._render(messages)[0] if states is not None else []
            if states is not None:
                state = states.load(tokens)
                if state is not None:
                    self._llm.cache[state.input_ids[: state.n_tokens].tolist()] = state
                    return
            self._llm.create_chat_completion(**self._request(messages, None, 1, 0.0))
            if states is not None:
                try:
                    # the state just cached (logits already cut to one row), not a fresh full copy
                    states.save(tokens, self._llm.cache[tokens])
                except (KeyError, OSError) as exc:  # a full disk costs the next start-up time, nothing else
                    log.warning("could not keep the evaluated system prompt on disk: %s", exc)

    def chat(
        self,
        messages: Sequence[Message],
        *,
        schema: dict[str, Any] | None = None,
        max_tokens: int = 256,
        temperature: float = 0.0,
        top_logprobs: int = 0,
    ) -> ChatResult:
        kwargs = self._request(messages, schema, max_tokens, temperature)
        if top_logprobs:
            # llama-cpp-python's own logprobs need logits_all=True (logits for every prompt token,
            # a large cost on every call); one generated token leaves the context holding exactly
            # the logits of the first position, which is all a probe needs
            kwargs["max_tokens"] = 1
        start = time.perf_counter()
        first: dict[str, float] = {}
        with self._lock:
            try:
                out = self._llm.create_chat_completion(**kwargs)
            except ValueError as exc:
                # llama-cpp-python raises ValueError for prompts longer than the context (#416)
                raise BackendError(f"llama.cpp refused the request: {exc}") from exc
            if top_logprobs:
                first = self._first_position_logprobs(top_logprobs)
        choice = out["choices"][0]
        usage = out.get("usage", {})
        return ChatResult(
            # grammar-constrained output can trail whitespace until max_tokens (llama-cpp-python #637)
            text=(choice["message"].get("content") or "").strip(),
            prompt_tokens=int(usage.get("prompt_tokens", 0)),
            completion_tokens=int(usage.get("completion_tokens", 0)),
            latency_s=time.perf_counter() - start,
            first_token_logprobs=first,
            finish_reason=str(choice.get("finish_reason") or "stop"),
        )
