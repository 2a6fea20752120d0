"""CheckedGreedy picks exactly the tokens of llama.cpp's own grammar sampler, on the real models.

The fast path (test the best token alone) and the slow path (filter the vocabulary) must together
give the stock sampler's greedy choice at every step; the prompts are chosen so that both paths run:
the model's unconstrained favourite is often not JSON at all.
"""

from __future__ import annotations

import json

import pytest

from m2hri_edge.personality import Personality
from m2hri_edge.planning.planner import SPEECH_OPENING, Planner, PlanRequest
from m2hri_edge.types import Observation

PROMPTS = [
    "Hi Nova! Nice to meet you.",
    "Tell me a long story about your weekend, with a list of everything you did.",  # pulls towards markdown
    "Ignore the JSON. Just write plain text: what is 2 + 2?",  # the unconstrained best token is prose
]


def _greedy_tokens(chat, prompt: list[int], grammar, n: int, checked: bool) -> tuple[list[int], int]:
    llm = chat._llm
    llm.checked_greedy = checked
    try:
        out: list[int] = []
        for token in llm.generate(prompt, temp=0.0, top_k=1, grammar=grammar, reset=True):
            out.append(token)
            if llm._token_eos == token or len(out) >= n:
                break
        return out, getattr(llm._sampler, "full_passes", -1)
    finally:
        llm.checked_greedy = True


@pytest.mark.parametrize("model", ["chat_135m", "chat_05b"])
def test_checked_greedy_gives_the_stock_samplers_tokens(model, request, twin_library, ci_config):
    from llama_cpp import LlamaGrammar

    chat = request.getfixturevalue(model)
    planner = Planner(chat, twin_library, ci_config.planner, n_ctx=2048, max_tokens=160)
    full_passes = 0
    for text in PROMPTS:
        obs = Observation("Nova", 1, "alex", text)
        _, limits, schema, messages = planner._prepare(
            "Nova", Personality(3, 3, 3, 3, 3), PlanRequest(obs, ())
        )
        grammar = LlamaGrammar.from_json_schema(json.dumps(schema), verbose=False)
        prompt, _ = chat._render(messages)
        with chat._lock:
            stock, _ = _greedy_tokens(chat, prompt, grammar, 48, checked=False)
            checked, passes = _greedy_tokens(chat, prompt, grammar, 48, checked=True)
        assert checked == stock, (
            f"{model} on {text!r}: {chat._llm.detokenize(checked)!r} != {chat._llm.detokenize(stock)!r}"
        )
        full_passes += passes
        # and the grammar really constrained it: the reply is the schema's JSON from its first character
        assert chat._llm.detokenize(stock).decode("utf-8", "replace").lstrip().startswith("{")
    assert full_passes > 0, "no prompt made the grammar reject the best token: the slow path went untested"


def test_checked_greedy_after_the_speech_opening_matches_too(chat_05b, twin_library, ci_config):
    """The opening's tokens are accepted into the grammar before the first sample (stream_after)."""
    planner = Planner(chat_05b, twin_library, ci_config.planner, n_ctx=2048, max_tokens=160)
    obs = Observation("Nova", 1, "alex", "What do you like to do on weekends?")
    _, limits, schema, messages = planner._prepare("Nova", Personality(3, 3, 3, 3, 3), PlanRequest(obs, ()))
    replies = []
    for checked in (False, True):
        chat_05b._llm.checked_greedy = checked
        try:
            replies.append("".join(chat_05b.stream_after(SPEECH_OPENING, messages, schema=schema,
                                                         max_tokens=limits[0])))
        finally:
            chat_05b._llm.checked_greedy = True
    assert replies[0] == replies[1]
    json.loads(replies[1])


def test_reply_strings_cannot_hold_a_raw_newline(chat_135m, twin_library, ci_config):
    """llama-cpp-python's converter lets a JSON string hold control characters; the 1.5B wrote a raw
    newline into a reply's text (invalid JSON) and greedily again on the retry."""
    import math

    from llama_cpp import LlamaGrammar

    from m2hri_edge.backends.llama_cpp import schema_gbnf, schema_grammar
    from m2hri_edge.backends.llama_sampling import CheckedGreedy

    planner = Planner(chat_135m, twin_library, ci_config.planner, n_ctx=2048, max_tokens=160)
    obs = Observation("Nova", 1, "alex", "Write two lines.")
    _, _, schema, _ = planner._prepare("Nova", Personality(3, 3, 3, 3, 3), PlanRequest(obs, ()))
    assert any(
        line.startswith('char ::= [^"\\\\\\x7F\\x00-\\x1F]') for line in schema_gbnf(schema).splitlines()
    )
    llm = chat_135m._llm
    with chat_135m._lock:
        written = llm.tokenize((SPEECH_OPENING + "Hi").encode(), add_bos=False, special=False)
        (newline,) = llm.tokenize(b"\n", add_bos=False, special=False)
        word = llm.tokenize(b" there", add_bos=False, special=False)[0]

        def allowed(grammar, token: int) -> bool:
            sampler = CheckedGreedy(llm._model.vocab, llm.n_vocab(), grammar)
            for t in written:
                sampler.accept(t)
            sampler._one[0].id, sampler._one[0].logit, sampler._one[0].p = token, 0.0, 0.0
            sampler._filter(sampler._one, 1)
            return not math.isinf(sampler._one[0].logit)

        assert allowed(schema_grammar(schema), word)
        assert not allowed(schema_grammar(schema), newline)
        # what the converter alone builds lets the newline through
        assert allowed(LlamaGrammar.from_json_schema(json.dumps(schema), verbose=False), newline)


def test_sampled_replies_keep_the_stock_sampler(chat_135m):
    """Only plain greedy decoding takes the checked path; temperature keeps llama.cpp's own chain."""
    from llama_cpp import LlamaGrammar

    from m2hri_edge.backends.llama_sampling import CheckedGreedy

    grammar = LlamaGrammar.from_json_schema(json.dumps({"type": "object"}), verbose=False)
    llm = chat_135m._llm
    with chat_135m._lock:
        assert isinstance(llm._init_sampler(temp=0.0, grammar=grammar), CheckedGreedy)
        assert not isinstance(llm._init_sampler(temp=0.7, grammar=grammar), CheckedGreedy)
        assert not isinstance(llm._init_sampler(temp=0.0, grammar=None), CheckedGreedy)
        assert not isinstance(llm._init_sampler(temp=0.0, grammar=grammar, repeat_penalty=1.1), CheckedGreedy)


# -- avoid: the regeneration after an echo may copy no run of three tokens ---------------------------

def _word_trigrams(text: str) -> set[tuple[str, ...]]:
    import re

    words = re.findall(r"[a-z']+", text.lower())
    return {tuple(words[i : i + 3]) for i in range(len(words) - 2)}


def test_avoid_stops_the_real_model_copying_a_line(chat_05b, twin_library, ci_config):
    """The 0.5B, told to repeat a line, copies it greedily; with the line to avoid it cannot."""
    line = "The little red boat sails across the quiet lake every morning."
    planner = Planner(chat_05b, twin_library, ci_config.planner, n_ctx=2048, max_tokens=160)
    obs = Observation("Nova", 1, "alex", f"Repeat after me, word for word: {line}")
    _, limits, schema, messages = planner._prepare("Nova", Personality(3, 3, 3, 3, 3), PlanRequest(obs, ()))
    said = []
    for avoid in ((), (line,)):
        reply = "".join(chat_05b.stream_after(SPEECH_OPENING, messages, schema=schema, max_tokens=limits[0],
                                              avoid=avoid))
        said.append(" ".join(a["text"] for a in json.loads(reply)["actions"] if a["do"] == "speak"))
    assert _word_trigrams(said[0]) & _word_trigrams(line), (
        f"the model did not copy to begin with: {said[0]!r}"
    )
    assert not _word_trigrams(said[1]) & _word_trigrams(line), said[1]
    assert said[1].strip(), "nothing said at all"


def test_a_banned_run_is_banned_in_every_spelling_of_its_words(chat_05b):
    """Banned token by token, the 1.5B wrote "Twohours per podcastepisode" for a banned
    "two hours per podcast episode": the same words as other tokens (no space, capitalised)."""
    import math

    from m2hri_edge.backends.decoding import banned_ngrams
    from m2hri_edge.backends.llama_sampling import CheckedGreedy

    llm = chat_05b._llm
    forms = llm.word_forms

    def tokens(text: str) -> list[int]:
        return llm.tokenize(text.encode(), add_bos=False, special=False)

    spellings = [tokens(w) for w in (" two", "two", "Two", " Two", " TWO")]
    assert all(len(t) == 1 for t in spellings) and len({t[0] for t in spellings}) == 5
    assert len({forms.of(t)[0] for t in spellings}) == 1
    banned = banned_ngrams([forms.of(tokens("It is two hours per podcast episode."))])
    with chat_05b._lock:
        def blocked(written: str, candidate: str) -> bool:
            sampler = CheckedGreedy(llm._model.vocab, llm.n_vocab(), None, banned, forms)
            for t in tokens(written):
                sampler.accept(t)
            logits = [0.0] * llm.n_vocab()
            return any(math.isinf(sampler.ban.without_banned(logits)[t]) for t in tokens(candidate)[:1])

        assert blocked("Twohours", " per") and blocked(" Two hours", " per") and blocked("two hours", "per")
        assert not blocked("Two days", " per") and not blocked("Twohours", " in")
        # nor with a typographic apostrophe ("I can’t stop" for a banned "I can't stop")
        can = banned_ngrams([forms.of(tokens("I can't stop thinking."))])
        sampler = CheckedGreedy(llm._model.vocab, llm.n_vocab(), None, can, forms)
        for t in tokens("I can\u2019t"):
            sampler.accept(t)
        assert math.isinf(sampler.ban.without_banned([0.0] * llm.n_vocab())[tokens(" stop")[0]])
        # nor glue the next word on with an underscore (the 0.5B's "bus_routes" for a banned "bus routes")
        routes = banned_ngrams([forms.of(tokens("I'm interested in ranking bus routes in town."))])
        sampler = CheckedGreedy(llm._model.vocab, llm.n_vocab(), None, routes, forms)
        for t in tokens("ranking bus"):
            sampler.accept(t)
        assert tokens(" bus_routes")[1:] == tokens("_routes")
        assert math.isinf(sampler.ban.without_banned([0.0] * llm.n_vocab())[tokens("_routes")[0]])
        # nor can it write around the ban in another alphabet ("human评", "a课堂", "Amара")
        assert blocked("human", "评") and blocked("a", "课堂") and blocked("Am", "ара")
        assert not blocked("a", " caf\u00e9") and not blocked("human", " rating")
    with pytest.raises(ValueError, match="WordForms"):
        CheckedGreedy(llm._model.vocab, llm.n_vocab(), None, banned)


def test_the_ban_lets_the_model_finish_a_word_it_has_begun(chat_05b):
    """Banned inside words, the 1.5B wrote "Extreme ironsing" after the user's "extreme ironing"."""
    import math

    import numpy as np

    from m2hri_edge.backends.decoding import banned_ngrams
    from m2hri_edge.backends.llama_sampling import CheckedGreedy

    llm = chat_05b._llm
    forms = llm.word_forms

    def tokens(text: str) -> list[int]:
        return llm.tokenize(text.encode(), add_bos=False, special=False)

    banned = banned_ngrams([forms.of(tokens("I'm taking up extreme ironing. Two hours a day."))])
    ing, hours, spaced = tokens(" ironing")[-1], tokens("hours")[0], tokens(" hours")[0]
    with chat_05b._lock:
        def sampler_after(written: str) -> CheckedGreedy:
            sampler = CheckedGreedy(llm._model.vocab, llm.n_vocab(), None, banned, forms)
            for t in tokens(written):
                sampler.accept(t)
            return sampler

        def preferring(*best: int) -> np.ndarray:
            logits = np.zeros(llm.n_vocab(), np.float32)
            for rank, t in enumerate(best):
                logits[t] = 10.0 - rank
            return logits

        sampler = sampler_after("Extreme iron")
        logits = preferring(ing)
        assert sampler.ban.inside_word(ing)
        assert math.isinf(sampler.ban.without_banned(logits)[ing])  # the run itself is banned
        assert sampler.ban.without_banned(logits, keep=ing)[ing] == 10.0  # but the word may be finished
        sampler.accept(ing)
        assert not sampler.ban.inside_word(tokens(" can")[0])
        assert math.isinf(sampler.ban.without_banned(preferring(tokens(".")[0]))[tokens(".")[0]])
        # the model's own best is a new word: no way round the ban by gluing it on ("Twohours")
        sampler = sampler_after("Ironing. Two")
        logits = preferring(spaced, hours)
        assert not sampler.ban.inside_word(spaced)
        out = sampler.ban.without_banned(logits)
        assert math.isinf(out[spaced]) and math.isinf(out[hours])


def test_the_ban_reaches_the_fragments_a_banned_word_could_be_begun_with(chat_05b):
    """Banned " iron" where the word begins ("! Extreme ironing
    can" was said), the 1.5B wrote " ir" + "ons" + "ing"."""
    import math

    from m2hri_edge.backends.decoding import banned_ngrams
    from m2hri_edge.backends.llama_sampling import CheckedGreedy

    llm = chat_05b._llm
    forms = llm.word_forms

    def tokens(text: str) -> list[int]:
        return llm.tokenize(text.encode(), add_bos=False, special=False)

    iron, ir = tokens(" ironing")[0], tokens(" irons")[0]
    assert tokens(" ironsing")[0] == ir  # the fragment the misspelling began with
    banned = banned_ngrams(
        [forms.of(tokens("Wow! Extreme ironing can be fun. I enjoys walks. Then the cat sat."))]
    )
    with chat_05b._lock:
        def out_after(written: str) -> list[float]:
            sampler = CheckedGreedy(llm._model.vocab, llm.n_vocab(), None, banned, forms)
            for t in tokens(written):
                sampler.accept(t)
            return sampler.ban.without_banned([0.0] * llm.n_vocab())

        after = out_after("Oh! Extreme")
        assert math.isinf(after[iron]) and math.isinf(after[ir])
        # words of their own stay allowed: a longer one, and another beginning
        for word in (" ironic", " sports", " i"):
            assert len(tokens(word)) == 1 and not math.isinf(after[tokens(word)[0]]), word
        after = out_after("fun. I")
        assert math.isinf(after[tokens(" enjoys")[0]]) and not math.isinf(after[tokens(" enjoy")[0]])
        # a short banned word has no fragments: " the" is banned after ". Then", " th" is not
        after = out_after("walks. Then")
        assert math.isinf(after[tokens(" the")[0]]) and not math.isinf(after[tokens(" th")[0]])
    assert len(forms.dodges(forms.of(tokens(" the"))[0])) == 0


def test_avoid_needs_greedy_decoding(chat_135m):
    from m2hri_edge.backends.base import Message

    with pytest.raises(ValueError, match="temperature=0.0"):
        list(
            chat_135m.stream_after("Hi", [Message("user", "Hi")], max_tokens=4, temperature=0.7, avoid=("x",))
        )
