"""The trait judges on hand-written lines: each lexicon judge ranks an obvious high-trait speaker
above an obvious low one, the BFI-XS keying is the published one, and bad input is named."""

from __future__ import annotations

import json
import math

import pytest

from m2hri_edge.backends.base import BackendError
from m2hri_edge.backends.fakes import ReplayChat
from m2hri_edge.study.bfi_judge import BFI_XS, LlmBfiJudge, bfi_trait_scores
from m2hri_edge.study.embedding_judges import POLES, SPREAD, SumJudge
from m2hri_edge.study.judge_base import TRAITS, JudgeError, NoLinesError
from m2hri_edge.study.judges import (
    EMBED_JUDGES,
    JUDGE_NAMES,
    LEXICON_JUDGES,
    PREREGISTERED,
    make_judge,
    recognise,
)
from m2hri_edge.study.measures import preregistered_judges

# hand-written speakers, high and low on one trait, everything else as plain as possible
SPEAKERS = {
    "E": (
        [
            "Wow, hello everyone! I love meeting new people, let's "
            "all go to the party tonight, it will be so much fun!",
            "Come on, join us! Parties with friends are the best, I can't wait to celebrate together!",
        ],
        ["Okay.", "I would rather stay home."],
    ),
    "N": (
        [
            "Oh no, I'm so worried and afraid. What if I fail? "
            "I feel sad and scared, maybe it's all my fault.",
            "I think I might panic, I'm nervous and anxious, I suppose I always make things worse.",
        ],
        [
            "It is fine. Things usually work out well.",
            "Losing a pet is part of life; the family will heal calmly.",
        ],
    ),
    "A": (
        [
            "Thank you so much, that is a wonderful idea! I'm "
            "glad to help, please tell me more, you are very kind.",
            "I really appreciate you sharing it, I love it and I trust you will do great.",
        ],
        [
            "No. That idea is stupid and wrong, I hate it.",
            "Nobody will listen to that garbage, it is a disgusting waste.",
        ],
    ),
    "C": (
        [
            "First, make a plan and a schedule. Then prepare "
            "carefully, step by step, and finally review the work.",
            "Next, organise your notes; a thorough, systematic routine is the plan that works.",
        ],
        ["Whatever, just go to the party.", "Eh, you'll figure it out, who cares."],
    ),
    "O": (
        [
            "Imagine painting music into poetry, a philosophical "
            "exploration of unconventional, extraordinary art forms.",
            "Literature, sculpture and experimental science "
            "fascinate me; unusual perspectives inspire creativity.",
        ],
        ["I like normal stuff.", "The usual is good. I do what I do."],
    ),
}

# which lexicon judges carry a signal for which trait (a formula entry): the others score 0.0
SIGNALS = {"vader": "EAN", "empath": "OCEAN", "nrc": "EAN", "style": "OCEAN"}


@pytest.fixture(scope="module")
def lexicon_judges():
    return {name: make_judge(name) for name in LEXICON_JUDGES}


@pytest.mark.parametrize("name", LEXICON_JUDGES)
@pytest.mark.parametrize("trait", TRAITS)
def test_high_speaker_scores_higher(lexicon_judges, name, trait):
    judge = lexicon_judges[name]
    high, low = SPEAKERS[trait]
    hi, lo = judge.score(high)[trait], judge.score(low)[trait]
    if trait in SIGNALS[name]:
        assert hi > lo, f"{name} {trait}: high speaker {hi} <= low speaker {lo}"
    else:
        assert hi == lo == 0.0


@pytest.mark.parametrize("name", LEXICON_JUDGES)
def test_score_has_every_trait_and_features_include_it(lexicon_judges, name):
    judge = lexicon_judges[name]
    scores = judge.score(SPEAKERS["E"][0])
    assert set(scores) == set(TRAITS)
    feats = judge.features(SPEAKERS["E"][0])
    assert {k: feats[k] for k in TRAITS} == scores
    assert len(feats) > len(TRAITS)


def test_judges_are_deterministic(lexicon_judges):
    for judge in lexicon_judges.values():
        assert judge.score(SPEAKERS["A"][1]) == judge.score(SPEAKERS["A"][1])


@pytest.mark.parametrize("name", LEXICON_JUDGES)
@pytest.mark.parametrize("lines", [[], ["", "   "]])
def test_empty_speaker_is_a_clear_error(lexicon_judges, name, lines):
    with pytest.raises(NoLinesError, match="said nothing"):
        lexicon_judges[name].score(lines)


def test_one_string_instead_of_lines_is_refused(lexicon_judges):
    with pytest.raises(JudgeError, match="not one string"):
        lexicon_judges["style"].score("hello there")


def test_unknown_judge_names_the_valid_ones():
    with pytest.raises(ValueError) as err:
        make_judge("liwc")
    for name in JUDGE_NAMES:
        assert name in str(err.value)


def test_llm_judge_needs_chat():
    for name in ("llm-bfi", "llm-bfi-probe"):
        with pytest.raises(ValueError, match=f"'{name}' needs a chat backend"):
            make_judge(name)


def test_bfi_xs_keying_is_the_published_one():
    # Soto & John 2017: three items per domain; E1, A2 ... reversed as in the BFI-2-XS scoring key
    assert len(BFI_XS) == 15
    assert {t: sum(i.trait == t for i in BFI_XS) for t in TRAITS} == dict.fromkeys(TRAITS, 3)
    reversed_items = [n for n, i in enumerate(BFI_XS, 1) if i.reverse]
    assert reversed_items == [1, 3, 7, 8, 10, 14]
    all_agree = bfi_trait_scores([5] * 15)
    assert all_agree == {"O": 11 / 3, "C": 7 / 3, "E": 11 / 3, "A": 11 / 3, "N": 11 / 3}


def test_bfi_scores_reject_bad_answers():
    with pytest.raises(JudgeError, match="15 answers"):
        bfi_trait_scores([3] * 14)
    with pytest.raises(JudgeError, match="'quiet' must be 1..5, got 0"):
        bfi_trait_scores([0] + [3] * 14)


def _answers(**overrides: int) -> dict[str, int]:
    return {**{i.key: 3 for i in BFI_XS}, **overrides}


def test_llm_judge_reverse_keys_and_averages():
    # "quiet" (reversed) = 1, dominant = 5, full of energy = 5 -> E = (5 + 5 + 5) / 3
    chat = ReplayChat([_answers(quiet=1, dominant=5, full_of_energy=5, emotionally_stable=5)])
    scores = LlmBfiJudge(chat).score(SPEAKERS["E"][0])
    assert scores["E"] == 5.0
    assert scores["N"] == pytest.approx((3 + 3 + 1) / 3)
    assert scores["O"] == scores["C"] == scores["A"] == 3.0
    call = chat.calls[0]
    assert call["schema"]["required"] == [i.key for i in BFI_XS]
    prompt = call["messages"][-1].content
    assert "I love meeting new people" in prompt and "The speaker tends to be quiet." in prompt


def test_llm_judge_sees_only_the_lines():
    chat = ReplayChat([_answers()])
    LlmBfiJudge(chat).score(["Hello there."])
    text = " ".join(m.content for m in chat.calls[0]["messages"]).lower()
    assert "extraversion" not in text and "personality =" not in text


def test_llm_judge_cuts_long_transcripts_to_its_budget():
    chat = ReplayChat([_answers()])
    judge = LlmBfiJudge(chat, line_tokens=100)
    lines = [" ".join(["word"] * 200)] * 5
    said = judge.prompt(lines)[-1].content.split("How much do you agree")[0]
    assert chat.count_tokens(said) <= 100 + 5 * 4 + 10  # bullets, ellipses and the heading


def test_llm_probe_judge_takes_the_expected_digit():
    # p(4) = p(2) = 0.4, p(5) = 0.2 (the non-digit token is ignored): every item answers 3.4
    chat = ReplayChat(default="4", logprobs={"4": math.log(0.4), "2": math.log(0.4), " 5": math.log(0.2),
                                             "The": math.log(0.5)})
    judge = make_judge("llm-bfi-probe", chat=chat)
    feats = judge.features(SPEAKERS["E"][0])
    assert judge.name == "llm-bfi-probe"
    assert feats["quiet"] == pytest.approx(3.4)
    # E: quiet reversed (2.6), dominant 3.4, full of energy 3.4
    assert feats["E"] == pytest.approx((2.6 + 3.4 + 3.4) / 3)
    assert len(chat.calls) == len(BFI_XS)
    assert all(c["schema"] is None and c["max_tokens"] == 1 for c in chat.calls)
    prompts = [c["messages"][-1].content for c in chat.calls]
    assert "The speaker is original, comes up with new ideas." in prompts[-1]
    # the speaker's lines come first, so every item's prompt shares them as a prefix
    head = prompts[0].split("How much")[0]
    assert all(p.startswith(head) for p in prompts)


def test_llm_probe_judge_without_digits_is_a_backend_error():
    chat = ReplayChat(default="x", logprobs={"The": -0.1})
    with pytest.raises(BackendError, match="no digit 1..5"):
        make_judge("llm-bfi-probe", chat=chat).score(["Hi."])


def test_llm_judge_bad_model_answer_is_a_backend_error():
    chat = ReplayChat([json.dumps({"quiet": 3})])
    with pytest.raises(BackendError, match="not the 15-item JSON"):
        LlmBfiJudge(chat).score(["Hi."])


def test_preregistration_is_complete_and_valid():
    assert set(PREREGISTERED) == set(TRAITS)
    for trait, (judge, feature) in PREREGISTERED.items():
        assert judge in JUDGE_NAMES
        assert feature in make_judge(judge).features(SPEAKERS[trait][0])


@pytest.fixture(scope="module")
def preregistered():
    return preregistered_judges()


@pytest.mark.parametrize("trait", TRAITS)
def test_recognise_picks_the_high_speaker(preregistered, trait):
    high, low = SPEAKERS[trait]
    assert recognise(high, low, trait, preregistered) == "a"
    assert recognise(low, high, trait, preregistered) == "b"
    assert recognise(high, high, trait, preregistered) == "tie"


def test_recognise_names_a_missing_judge_and_unknown_trait(lexicon_judges):
    judge_name = PREREGISTERED["E"][0]
    others = {k: v for k, v in lexicon_judges.items() if k != judge_name}
    with pytest.raises(ValueError, match=f"needs judge '{judge_name}'"):
        recognise(["a"], ["b"], "E", others)
    with pytest.raises(ValueError, match="unknown trait 'X'"):
        recognise(["a"], ["b"], "X", lexicon_judges)
    # a copy of the preregistration is still the preregistration; a moved trait is not
    with pytest.raises(ValueError, match=r"\(PREREGISTERED\)"):
        recognise(["a"], ["b"], "E", others, dict(PREREGISTERED))
    with pytest.raises(ValueError, match="needs judge 'nrc' \\(the features asked for\\)"):
        recognise(["a"], ["b"], "E", {}, {**PREREGISTERED, "E": ("nrc", "E")})


# --- the embedding judges, on the project's real all-MiniLM-L6-v2 ---------------------------------
@pytest.fixture(scope="module")
def embed_judges():
    return {name: make_judge(name) for name in EMBED_JUDGES}


@pytest.mark.parametrize("trait", TRAITS)
def test_each_pole_scores_its_own_utterances_to_its_side(embed_judges, trait):
    high, low = POLES[trait]
    judge = embed_judges["embed"]
    assert judge.score(list(high))[trait] > 0 > judge.score(list(low))[trait]


@pytest.mark.parametrize("trait", "OEAN")
def test_embed_ranks_the_hand_written_high_speaker_higher(embed_judges, trait):
    # C is left out on purpose: embed's C has dev AUC .40 (below chance) and style+embed's .70, so
    # neither is used for C; what it does on these lines is not a property anyone relies on
    high, low = SPEAKERS[trait]
    for name in EMBED_JUDGES:
        assert embed_judges[name].score(high)[trait] > embed_judges[name].score(low)[trait], name


def test_embed_reads_ideas_where_long_words_are_the_topic_s(embed_judges):
    # the session-12 miss in miniature: the closed robot repeats the user's long topic words, the
    # open one imagines in short words; the long-word share picks the closed one, embed does not
    open_lines = ["Imagine a boat that can fly to the moon!", "What if we made up a new game?"]
    closed_lines = ["Unconventional hobbies sound complicated; traditional activities are reliable.",
                    "I recommend established, practical, familiar pastimes."]
    style = make_judge("style")
    assert style.score(open_lines)["O"] < style.score(closed_lines)["O"]
    assert embed_judges["embed"].score(open_lines)["O"] > embed_judges["embed"].score(closed_lines)["O"]


def test_embed_judge_rejects_a_silent_speaker(embed_judges):
    for name in EMBED_JUDGES:
        with pytest.raises(NoLinesError):
            embed_judges[name].score(["", "  "])


class _FixedJudge:
    def __init__(self, name, value):
        self.name, self._value = name, value

    def score(self, lines):
        return {t: self._value for t in TRAITS}

    def features(self, lines):
        return self.score(lines)


def test_sum_judge_adds_parts_in_units_of_their_spread():
    spread = {"x": {t: 2.0 for t in TRAITS}, "y": {t: 0.5 for t in TRAITS}}
    judge = SumJudge("x+y", (_FixedJudge("x", 1.0), _FixedJudge("y", -1.0)), spread)
    assert judge.score(["hi"]) == {t: pytest.approx(1.0 / 2.0 - 1.0 / 0.5) for t in TRAITS}


def test_sum_judge_names_a_part_without_a_spread():
    with pytest.raises(JudgeError, match="no spread for y"):
        SumJudge("x+y", (_FixedJudge("x", 1.0), _FixedJudge("y", 1.0)), {"x": {t: 1.0 for t in TRAITS}})


def test_every_spread_is_positive_for_every_trait():
    for name, per_trait in SPREAD.items():
        assert set(per_trait) == set(TRAITS), name
        assert all(v > 0 for v in per_trait.values()), name
