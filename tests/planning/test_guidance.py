"""Contrastive persona guidance: the logit arithmetic, and what the planner hands the backend."""

from __future__ import annotations

import math

import numpy as np
import pytest

from m2hri_edge.backends.decoding import guided_logits, word_edges
from m2hri_edge.backends.fakes import PrefillReplayChat
from m2hri_edge.config import PlannerConfig
from m2hri_edge.personality import Personality, opposite, persona_block, style_rules
from m2hri_edge.planning.planner import SPEECH_OPENING, Planner, PlanRequest
from m2hri_edge.types import Observation

BLUNT = Personality(openness=3, conscientiousness=3, extraversion=3, agreeableness=1, neuroticism=3)
WARM = Personality(openness=3, conscientiousness=3, extraversion=3, agreeableness=5, neuroticism=3)
NEUTRAL = Personality(3, 3, 3, 3, 3)


def test_the_token_the_prompt_favours_over_the_contrast_wins():
    # token 0 is the model's favourite under both prompts; token 1 is nearly as good here and much
    # worse under the contrast: guided, it wins
    p = np.array([2.0, 1.8, -1.0, -5.0], dtype=np.float32)
    q = np.array([2.0, -1.0, -1.0, -5.0], dtype=np.float32)
    assert int(np.argmax(p)) == 0
    assert int(np.argmax(guided_logits(p, q, scale=1.0))) == 1


def test_without_scale_or_with_the_same_logits_the_order_is_the_models():
    rng = np.random.default_rng(0)
    p = rng.normal(size=50).astype(np.float32)
    q = rng.normal(size=50).astype(np.float32)
    plausible = p - np.logaddexp.reduce(p) >= (p - np.logaddexp.reduce(p)).max() + math.log(0.1)
    for out in (guided_logits(p, q, scale=0.0), guided_logits(p, p, scale=3.0)):
        # the plausible tokens keep their order, and come before every implausible one
        assert list(np.argsort(-out)[: plausible.sum()]) == list(
            np.argsort(-np.where(plausible, p, -np.inf))[: plausible.sum()]
        )
        assert out[plausible].min() > out[~plausible].max()


def test_an_implausible_token_cannot_win_on_its_ratio_alone():
    # token 2 is unlikely under the prompt (p far below a tenth of the best) and far less likely under
    # the contrast: a large ratio, but it stays below the plausible tokens
    p = np.array([3.0, 2.5, -2.0], dtype=np.float32)
    q = np.array([3.0, 2.5, -30.0], dtype=np.float32)
    out = guided_logits(p, q, scale=5.0)
    assert int(np.argmax(out)) == 0
    # still ranked among the implausible by the model's own logits, so a grammar that allows only it gets it
    assert out[2] > -np.inf


def test_the_opposite_personality_mirrors_every_level():
    assert opposite(BLUNT) == WARM
    assert opposite(NEUTRAL) == NEUTRAL
    assert opposite(opposite(Personality(1, 2, 4, 5, 3))) == Personality(1, 2, 4, 5, 3)


def _planner(library, **cfg):
    chat = PrefillReplayChat(default=SPEECH_OPENING + 'Honestly, that sounds dull."}]}')
    return chat, Planner(chat, library, PlannerConfig(**cfg), n_ctx=2048, max_tokens=200)


def _request(text="I want a podcast that ranks bus routes."):
    return PlanRequest(
        Observation("Nova", 1, "sam", text), ("sam: Hi robots.", "Orion: Hello Sam!"), others=("Orion",)
    )


def test_guidance_hands_the_backend_the_opposite_characters_prompt(library):
    chat, planner = _planner(library, persona_guidance=1.0)
    planner.plan("Nova", BLUNT, _request(), dispatch=lambda action: None)
    call = chat.calls[-1]
    assert call["guidance"] == 1.0
    mine, theirs = call["messages"], call["contrast"]
    assert [m.role for m in theirs] == [m.role for m in mine]
    # the system prompt has the warm persona instead of the blunt one, and nothing else changed
    assert persona_block(BLUNT) in mine[0].content and persona_block(WARM) in theirs[0].content
    assert mine[0].content.replace(persona_block(BLUNT), persona_block(WARM)) == theirs[0].content
    # the turn's reminder is swapped too; the conversation and the user's words are the same
    assert style_rules(BLUNT) in mine[1].content and style_rules(BLUNT) not in theirs[1].content
    assert style_rules(WARM) in theirs[1].content
    assert mine[1].content.replace(style_rules(BLUNT), style_rules(WARM)) == theirs[1].content


def test_no_guidance_by_default_for_a_neutral_robot_or_on_a_sampled_retry(library):
    chat, planner = _planner(library)
    planner.plan("Nova", BLUNT, _request(), dispatch=lambda action: None)
    assert chat.calls[-1]["contrast"] == [] and chat.calls[-1]["guidance"] == 0.0

    chat, planner = _planner(library, persona_guidance=1.0)
    planner.plan("Nova", NEUTRAL, _request(), dispatch=lambda action: None)
    assert chat.calls[-1]["contrast"] == []  # nothing to contrast with

    # a refusal is retried sampled (retry_temperature): guidance is greedy only, so that try has none
    chat = PrefillReplayChat(replies=[SPEECH_OPENING + "I'm sorry, but I can't assist with that.\"}]}",
                                      SPEECH_OPENING + 'Well, it sounds dull."}]}'])
    planner = Planner(chat, library, PlannerConfig(persona_guidance=1.0), n_ctx=2048, max_tokens=200)
    planner.plan("Nova", BLUNT, _request(), dispatch=lambda action: None)
    assert len(chat.calls) == 2
    assert chat.calls[0]["guidance"] == 1.0
    assert chat.calls[1]["temperature"] > 0 and chat.calls[1]["contrast"] == []


def test_guidance_is_a_bounded_config_value():
    from m2hri_edge.config import ConfigError, build_section

    assert build_section(PlannerConfig, {"persona_guidance": 1.5}, "planner").persona_guidance == 1.5
    with pytest.raises(ConfigError, match="persona_guidance"):
        build_section(PlannerConfig, {"persona_guidance": -1}, "planner")


def test_the_session_pre_evaluates_each_robots_contrast_between_turns(library):
    from m2hri_edge.backends.fakes import HashEmbedder, WarmingPrefillChat
    from m2hri_edge.config import config_from_dict
    from m2hri_edge.session import Components, build_session
    from tests.helpers import policy, say, two_agents

    for guidance, expected in ((0.0, 0), (1.0, 2)):
        chat = WarmingPrefillChat(default=policy(say("Hello there.")))
        cfg = config_from_dict(two_agents(planner={"persona_guidance": guidance}), "t")
        session = build_session(cfg, Components(chat, HashEmbedder(), library))
        try:
            assert session.ready(timeout=10)
            assert len(chat.contrasts) == expected
            for agent, messages in zip(cfg.agents, chat.contrasts, strict=False):
                contrast = messages[0].content
                # each robot's system prompt with the mirror personality's block
                assert persona_block(opposite(agent.personality)) in contrast
                assert persona_block(agent.personality) not in contrast
        finally:
            session.close()


@pytest.mark.parametrize(("piece", "edges"), [
    (b" ironing", (False, True)),   # starts a word, which may go on
    (b"oning", (True, True)),       # inside a word
    (b"'t", (True, True)),          # "haven" + "'t"
    (b"\xe2\x80\x99s", (True, True)),  # the same with a typographic apostrophe
    (b",", (False, False)),
    (b" ", (False, False)),
    (b"", (False, False)),
    (b"\xe2\x80", (True, True)),    # two bytes of a three-byte character
    (b"ing.", (True, False)),
])
def test_word_edges_say_where_a_token_joins_and_leaves_a_word(piece, edges):
    assert word_edges(piece) == edges
