"""The ``llm-bfi`` judges: the local chat model fills the BFI-2-XS about a speaker from its lines."""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from m2hri_edge.backends.base import BackendError, ChatBackend, Message
from m2hri_edge.study.judge_base import TRAITS, JudgeError, check_lines


# --- llm-bfi: the BFI-2-XS ----------------------------------------------------------------------
@dataclass(frozen=True)
class BfiItem:
    """One BFI-2-XS item: a schema key, the item text, its domain and whether it is reverse-keyed."""

    key: str
    text: str
    trait: str
    reverse: bool


# The BFI-2-XS (Soto, C. J., & John, O. P. (2017). Short and extra-short forms of the Big Five
# Inventory-2: The BFI-2-S and BFI-2-XS. Journal of Research in Personality, 68, 69-81), items
# in the published order, with the published domains and reverse keying. The same order is the
# column order of the human ratings in eval/personality, which :func:`bfi_trait_scores` also scores.
BFI_XS: tuple[BfiItem, ...] = (
    BfiItem("quiet", "Tends to be quiet.", "E", True),
    BfiItem("compassionate", "Is compassionate, has a soft heart.", "A", False),
    BfiItem("disorganized", "Tends to be disorganized.", "C", True),
    BfiItem("worries", "Worries a lot.", "N", False),
    BfiItem("fascinated_by_art", "Is fascinated by art, music, or literature.", "O", False),
    BfiItem("dominant", "Is dominant, acts as a leader.", "E", False),
    BfiItem("rude", "Is sometimes rude to others.", "A", True),
    BfiItem("slow_to_start_tasks", "Has difficulty getting started on tasks.", "C", True),
    BfiItem("depressed", "Tends to feel depressed, blue.", "N", False),
    BfiItem("no_interest_in_abstract_ideas", "Has little interest in abstract ideas.", "O", True),
    BfiItem("full_of_energy", "Is full of energy.", "E", False),
    BfiItem("assumes_best_about_people", "Assumes the best about people.", "A", False),
    BfiItem("reliable", "Is reliable, can always be counted on.", "C", False),
    BfiItem("emotionally_stable", "Is emotionally stable, not easily upset.", "N", True),
    BfiItem("original", "Is original, comes up with new ideas.", "O", False),
)

_BFI_SCHEMA: dict[str, Any] = {
    "type": "object",
    "properties": {item.key: {"type": "integer", "enum": [1, 2, 3, 4, 5]} for item in BFI_XS},
    "required": [item.key for item in BFI_XS],
    "additionalProperties": False,
}


def bfi_trait_scores(answers: Sequence[float]) -> dict[str, float]:
    """Domain scores (1..5) from the 15 answers in :data:`BFI_XS` order: reverse-keyed items are
    flipped (6 - answer) and each domain is the mean of its three items."""
    if len(answers) != len(BFI_XS):
        raise JudgeError(f"BFI-XS needs {len(BFI_XS)} answers, got {len(answers)}")
    keyed: dict[str, list[float]] = {t: [] for t in TRAITS}
    for item, answer in zip(BFI_XS, answers, strict=True):
        if not 1 <= answer <= 5:
            raise JudgeError(f"BFI-XS answer to {item.key!r} must be 1..5, got {answer}")
        keyed[item.trait].append(6.0 - answer if item.reverse else float(answer))
    return {t: sum(v) / len(v) for t, v in keyed.items()}


_BFI_SYSTEM = ("You are a careful personality rater. You read what one speaker said and rate the speaker "
               "on a questionnaire. Judge only from how the speaker talks.")
_BFI_SCALE = (
    "1 = disagree strongly, 2 = disagree a little, 3 = neutral, 4 = agree a little, 5 = agree strongly"
)


def _statement(item: BfiItem) -> str:
    return f"The speaker {item.text[0].lower()}{item.text[1:]}"


class LlmBfiJudge:
    """The chat model fills the BFI-2-XS about a speaker, from the speaker's lines only.

    Two ways to ask (``probe``):

    * ``llm-bfi`` (``probe=False``): one call, a JSON-schema-constrained answer of 15 integers 1..5.
    * ``llm-bfi-probe`` (``probe=True``): one first-token probe per item; the answer is the expected
      value of the digits 1..5 under the model's next-token probabilities. Small models answer the
      whole JSON form with one repeated number (qwen2.5-0.5b gives 4 to every item of every bot),
      which carries no information; the probability-weighted answer still moves with the text. The
      15 prompts share the speaker's lines as a prefix, which llama.cpp evaluates once.

    Args:
        chat: the chat backend (greedy decoding, so a speaker always gets the same answers).
        line_tokens: the prompt budget for the speaker's lines; each line gets an equal share and
            longer lines are cut, so a long transcript fits the model's context.
        probe: ask item by item through first-token probabilities instead of one JSON form.
    """

    def __init__(self, chat: ChatBackend, *, line_tokens: int = 1200, probe: bool = False) -> None:
        if line_tokens < 64:
            raise JudgeError(f"llm-bfi line_tokens must be at least 64, got {line_tokens}")
        self._chat = chat
        self._line_tokens = line_tokens
        self._probe = probe
        self.name = "llm-bfi-probe" if probe else "llm-bfi"

    def prompt(self, lines: Sequence[str], item: BfiItem | None = None) -> list[Message]:
        """The messages sent for one speaker: the whole form, or with ``item`` that one statement
        (exposed so tests and the docs can show them)."""
        kept = fit_lines(self._chat, check_lines(lines), self._line_tokens)
        said = "\n".join(f"- {line}" for line in kept)
        head = f"Everything the speaker said:\n{said}\n\n"
        if item is not None:
            user = (f"{head}How much do you agree with this statement about the speaker? ({_BFI_SCALE})\n"
                    f"{_statement(item)}\n\nAnswer with one digit from 1 to 5.")
        else:
            items = "\n".join(f"{i.key}: {_statement(i)}" for i in BFI_XS)
            user = (f"{head}How much do you agree with each statement about the speaker? ({_BFI_SCALE})\n"
                    f"{items}\n\nAnswer with one number per statement.")
        return [Message("system", _BFI_SYSTEM), Message("user", user)]

    def _probe_answer(self, lines: Sequence[str], item: BfiItem) -> float:
        result = self._chat.chat(self.prompt(lines, item), max_tokens=1, temperature=0.0, top_logprobs=20)
        probs = {int(tok.strip()): math.exp(lp) for tok, lp in result.first_token_logprobs.items()
                 if tok.strip() in ("1", "2", "3", "4", "5")}
        if not probs:
            raise BackendError(f"llm-bfi-probe: no digit 1..5 among the model's likely first tokens for "
                               f"{item.key!r}: {sorted(result.first_token_logprobs)[:10]}")
        return sum(k * p for k, p in probs.items()) / sum(probs.values())

    def answers(self, lines: Sequence[str]) -> dict[str, float]:
        """The model's raw (not reverse-keyed) answer per item key."""
        if self._probe:
            return {item.key: self._probe_answer(lines, item) for item in BFI_XS}
        result = self._chat.chat(self.prompt(lines), schema=_BFI_SCHEMA, max_tokens=256, temperature=0.0)
        try:
            data = json.loads(result.text)
            answers: dict[str, float] = {item.key: int(data[item.key]) for item in BFI_XS}
        except (json.JSONDecodeError, KeyError, TypeError, ValueError) as exc:
            raise BackendError(
                f"llm-bfi: the model's answer is not the 15-item JSON ({exc}): {result.text[:200]!r}"
            ) from None
        # a backend without grammar support (openai_http to some servers) may ignore the enum
        bad = {k: v for k, v in answers.items() if not 1 <= v <= 5}
        if bad:
            raise BackendError(f"llm-bfi: answers outside 1..5: {bad}")
        return answers

    def features(self, lines: Sequence[str]) -> dict[str, float]:
        raw = self.answers(lines)
        traits = bfi_trait_scores([raw[item.key] for item in BFI_XS])
        return {**{k: float(v) for k, v in raw.items()}, **traits}

    def score(self, lines: Sequence[str]) -> dict[str, float]:
        feats = self.features(lines)
        return {t: feats[t] for t in TRAITS}


def fit_lines(chat: ChatBackend, lines: Sequence[str], budget: int) -> list[str]:
    """``lines`` cut to about ``budget`` tokens of ``chat``'s model: each line gets an equal share
    (at least 16 tokens), a longer one keeps its first words and ends in " ...", and lines past the
    budget are left out."""
    share = max(budget // len(lines), 16)
    kept: list[str] = []
    used = 0
    for line in lines:
        if used + 16 > budget:
            break
        tokens = chat.count_tokens(line)
        cap = min(share, budget - used)
        if tokens > cap:
            words = line.split()
            line = " ".join(words[: max(1, len(words) * cap // tokens)]) + " ..."
            tokens = chat.count_tokens(line)
        kept.append(line)
        used += tokens
    return kept
