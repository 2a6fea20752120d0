"""The llama.cpp chat backend (llama-cpp-python), shared by every agent and the coordinator."""

from __future__ import annotations

import json
import logging
import math
import time
from collections import OrderedDict
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

from m2hri_edge.backends.base import BackendError, ChatResult, Message
from m2hri_edge.backends.decoding import Ngrams, WordForms, avoid_forms, banned_ngrams
from m2hri_edge.backends.llama_sampling import CheckedGreedy, Guidance, plain_greedy, token_pieces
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
                self._forms = WordForms(token_pieces(self._model.vocab, self._n_vocab))
            return self._forms

        def _init_sampler(self, *args: Any, **kwargs: Any) -> Any:
            banned, self.banned = self.banned, {}
            guide, self.guide = self.guide, None
            if banned or guide is not None or (self.checked_greedy and plain_greedy(kwargs)):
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

        ``avoid``: texts the continuation may not copy any run of ``decoding.AVOID_NGRAM`` tokens from
        (greedy decoding only). Each text is tokenized whole and sentence by sentence, so a copy
        that starts mid-line is caught as well as one that starts at a sentence.

        ``contrast`` and ``guidance`` (greedy decoding only): the same conversation under a contrasting
        system prompt, and how strongly the continuation is pushed away from what the model would
        write there (``decoding.guided_logits``; 0 is no guidance). See :class:`Guidance`. A contrast equal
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
                         for t in avoid_forms(avoid)])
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
