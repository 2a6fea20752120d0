"""Persona guidance on a real model: the guide context reads exactly the reply, under the grammar."""

from __future__ import annotations

import json

import pytest

from m2hri_edge.backends.base import Message
from m2hri_edge.personality import Personality
from m2hri_edge.planning.planner import SPEECH_OPENING, Planner, PlanRequest
from m2hri_edge.types import Observation

BLUNT = Personality(openness=3, conscientiousness=3, extraversion=3, agreeableness=1, neuroticism=3)


def _prepared(chat, library, cfg):
    planner = Planner(chat, library, cfg.planner, n_ctx=2048, max_tokens=160)
    request = PlanRequest(
        Observation("Nova", 1, "sam", "I want to start a podcast that ranks bus routes."), ()
    )
    _, limits, schema, messages = planner._prepare("Nova", BLUNT, request)
    return planner, limits[0], schema, messages


def test_a_contrast_equal_to_the_prompt_changes_nothing(chat_135m, twin_library, ci_config):
    _, max_tokens, schema, messages = _prepared(chat_135m, twin_library, ci_config)
    # a cold and a warm prompt can decode differently on AVX2 kernels (other batch shapes), so the
    # plain and the guided reply are both decoded from the same kept prompt
    "".join(chat_135m.stream_after(SPEECH_OPENING, messages, schema=schema, max_tokens=max_tokens))
    plain = "".join(chat_135m.stream_after(SPEECH_OPENING, messages, schema=schema, max_tokens=max_tokens))
    guides = dict(chat_135m._guides)
    same = "".join(chat_135m.stream_after(SPEECH_OPENING, messages, schema=schema, max_tokens=max_tokens,
                                          contrast=list(messages), guidance=1.0))
    assert same == plain
    assert chat_135m._guides == guides  # no guide was read: equal prompts are no contrast, by construction


# how far two llama.cpp contexts may disagree on the same tokens evaluated in other batch shapes
# (log-probabilities); bit-identical on the AVX-512 build here, not on AVX2 kernels
CONTEXT_TOLERANCE = 0.05


def _log_softmax(logits):
    import numpy as np

    x = np.asarray(logits, dtype=np.float64)
    return x - np.logaddexp.reduce(x)


def test_the_guide_sees_the_prompt_as_the_model_does_within_the_stated_tolerance(chat_135m, twin_library,
                                                                                  ci_config):
    import llama_cpp
    import numpy as np

    from m2hri_edge.backends.decoding import guided_logits
    from m2hri_edge.backends.llama_sampling import Guidance, eval_after_kept_prefix

    _, _, _, messages = _prepared(chat_135m, twin_library, ci_config)
    tokens = chat_135m._render(messages)[0] + chat_135m._llm.tokenize(SPEECH_OPENING.encode(), add_bos=False)
    main = llama_cpp.Llama(model_path=str(chat_135m.model_path), **chat_135m._context_args)
    guide = Guidance(llama_cpp.Llama(model_path=str(chat_135m.model_path), **chat_135m._context_args))
    try:
        eval_after_kept_prefix(main, tokens)  # whole, in n_batch chunks
        guide.begin(tokens[: len(tokens) // 3])  # in other pieces, as a guide kept from an earlier turn is
        guide.begin(tokens)
        n = main.n_vocab()
        p = np.ctypeslib.as_array(llama_cpp.llama_get_logits_ith(main._ctx.ctx, -1), shape=(n,)).copy()
        q = np.ctypeslib.as_array(llama_cpp.llama_get_logits_ith(guide._llm._ctx.ctx, -1), shape=(n,)).copy()
        gap = float(np.max(np.abs(_log_softmax(p) - _log_softmax(q))[_log_softmax(p) > -20]))
        assert gap < CONTEXT_TOLERANCE
        # guidance against an equal prompt can only reorder tokens closer than twice the gap
        top2 = np.sort(_log_softmax(p))[-2:]
        if top2[1] - top2[0] > 2 * gap:
            assert int(np.argmax(guided_logits(p, q, 1.0))) == int(np.argmax(p))
    finally:
        guide.close()
        main.close()


def test_the_guide_reads_the_contrast_prompt_and_every_token_of_the_reply(chat_135m, twin_library, ci_config):
    planner, max_tokens, schema, messages = _prepared(chat_135m, twin_library, ci_config)
    contrast = planner.contrast("Nova", BLUNT, messages)
    assert contrast and contrast != messages
    replies = []
    for guidance in (0.0, 3.0):
        replies.append(
            "".join(
                chat_135m.stream_after(
                    SPEECH_OPENING,
                    messages,
                    schema=schema,
                    max_tokens=max_tokens,
                    contrast=contrast,
                    guidance=guidance,
                )
            )
        )
    for reply in replies:
        try:  # the grammar still holds under guidance: the schema's JSON, or its beginning when cut short
            assert json.loads(reply)["actions"], reply
        except json.JSONDecodeError:
            assert chat_135m.count_tokens(reply[len(SPEECH_OPENING):]) >= max_tokens - 2, reply
    assert replies[1] != replies[0], "guidance 3 against the warm persona changed no token of the reply"
    guide = chat_135m._guides[contrast[0].content]
    llm = guide._llm
    prompt, _ = chat_135m._render(contrast)
    opening = chat_135m._llm.tokenize(SPEECH_OPENING.encode(), add_bos=False, special=False)
    held = llm.input_ids[: llm.n_tokens].tolist()
    assert held[: len(prompt) + len(opening)] == prompt + opening
    read = held[len(prompt) + len(opening):]
    assert len(read) == guide.read_tokens > 0
    # the very tokens the main context sampled, one by one (the main context has not evaluated its
    # last sampled token yet)
    main = chat_135m._llm
    written = main.input_ids[: main.n_tokens].tolist()
    own_prompt, _ = chat_135m._render(messages)
    assert written[len(own_prompt) + len(opening):] == read[: len(written) - len(own_prompt) - len(opening)]
    assert (
        chat_135m._llm.detokenize(read)
        .decode("utf-8", "replace")
        .startswith(replies[1][len(SPEECH_OPENING) :])
    )


def test_guidance_needs_greedy_decoding(chat_135m):
    messages = [Message("user", "Hi")]
    with pytest.raises(ValueError, match="temperature=0.0"):
        list(
            chat_135m.stream_after(
                "Hi", messages, max_tokens=4, temperature=0.7, contrast=messages, guidance=1.0
            )
        )


def test_a_warmed_contrast_is_kept_for_the_next_reply(chat_135m, twin_library, ci_config):
    planner, max_tokens, schema, messages = _prepared(chat_135m, twin_library, ci_config)
    contrast = planner.contrast("Nova", BLUNT, messages)
    prefix = [contrast[0]]
    chat_135m.warm_contrast(prefix)
    guide = chat_135m._guides[contrast[0].content]
    system, _ = chat_135m._render(prefix)
    held = guide._llm.input_ids[: guide._llm.n_tokens].tolist()
    assert held == system
    # the reply's prompt starts the same way: only what follows the system prompt is evaluated
    full, _ = chat_135m._render(contrast)
    common = next(i for i, (a, b) in enumerate(zip(system, full, strict=False)) if a != b)
    assert common > len(system) * 0.9


def test_inside_a_word_the_model_spells_as_it_would_unguided(chat_135m, twin_library, ci_config, monkeypatch):
    from m2hri_edge.backends import decoding, llama_sampling

    planner, max_tokens, schema, messages = _prepared(chat_135m, twin_library, ci_config)
    contrast = planner.contrast("Nova", BLUNT, messages)
    steps = []  # (inside a word, the model's own best token, the guide was asked)
    inside_word, apply = decoding.CopyBan.inside_word, llama_sampling.Guidance.apply

    def recorded_inside_word(self, token):
        inside = inside_word(self, token)
        steps.append([inside, token, False])
        return inside

    def recorded_apply(self, logits):
        steps[-1][2] = True
        return apply(self, logits)

    monkeypatch.setattr(decoding.CopyBan, "inside_word", recorded_inside_word)
    monkeypatch.setattr(llama_sampling.Guidance, "apply", recorded_apply)
    reply = "".join(chat_135m.stream_after(SPEECH_OPENING, messages, schema=schema, max_tokens=max_tokens,
                                           contrast=contrast, guidance=3.0))
    main = chat_135m._llm
    own_prompt, _ = chat_135m._render(messages)
    opening = main.tokenize(SPEECH_OPENING.encode(), add_bos=False, special=False)
    written = main.input_ids[len(own_prompt) + len(opening): main.n_tokens].tolist()
    assert written and len(steps) >= len(written), reply
    assert any(inside for inside, _, _ in steps), f"no word of {reply!r} spans two tokens"
    assert any(asked for _, _, asked in steps), "the guide was never asked"
    for (inside, best, asked), token in zip(steps, written, strict=False):
        assert asked != inside
        if inside:
            assert token == best, f"a guided token inside a word of {reply!r}"
