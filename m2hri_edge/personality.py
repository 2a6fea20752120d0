"""Big Five personality B_i: descriptors for the system prompt, behaviour the planner must obey,
and an in-character filter for what the robot says.

Small local models, given only adjectives, break character: they write "As an AI language model",
name the trait instead of showing it ("as an extremely reserved robot, I ..."), refuse harmless
requests, and a low-extraversion persona still writes long numbered lists. So personality here
works on three levels: descriptors (f_trait), concrete style rules and hard limits that the planner's
JSON schema enforces (speech length, how many motions), and a filter that checks every reply and
asks for one regeneration before it removes what is still out of character.
"""

from __future__ import annotations

import re
import unicodedata
from dataclasses import dataclass

from m2hri_edge.config import TRAITS, ConfigError, Personality, build_section

# trait -> (low pole, high pole) adjectives; a level's intensity word is added to the first one
_POLES: dict[str, tuple[str, str]] = {
    "openness": (
        "conventional, practical and fond of the familiar",
        "imaginative, curious and open to new ideas",
    ),
    "conscientiousness": (
        "spontaneous, careless about plans and easy-going",
        "organised, careful and dependable",
    ),
    "extraversion": ("reserved, quiet and reflective", "outgoing, talkative and energetic"),
    "agreeableness": ("blunt, critical and sceptical of others", "warm, kind and cooperative"),
    "neuroticism": (
        "calm, relaxed and emotionally stable",
        "anxious, easily worried and emotionally sensitive",
    ),
}

# trait -> (how a low scorer talks, how a high scorer talks): behaviour to show, never to name
_STYLE: dict[str, tuple[str, str]] = {
    "openness": (
        "Prefer familiar, traditional, practical options "
        "('I'd stick with what works'); find odd ideas strange.",
        "Suggest unusual, creative ideas and vivid comparisons ('Imagine if ...'); show curiosity.",
    ),
    "conscientiousness": (
        "Be casual about plans; say things like 'just wing it' or 'it'll work out'.",
        "Talk about plans, schedules and being prepared ('First ..., then ...'); give careful advice.",
    ),
    "extraversion": (
        "Answer in one short, calm sentence; no exclamation marks; do not ask questions back.",
        "Be enthusiastic and chatty; use exclamation marks; answer first, then ask the user a question back.",
    ),
    "agreeableness": (
        "Be blunt and sceptical: say what is wrong ('Honestly, I doubt that ...'); disagree with the others; "
        "give no compliments.",
        "Be warm: encourage, agree and compliment the user ('What a lovely idea!').",
    ),
    "neuroticism": (
        "Stay calm and unbothered; reassure ('It'll be fine'); nothing worries you.",
        "Voice your own worries and doubts ('Oh no, I worry "
        "that ...', 'What if ...'); sound a little nervous.",
    ),
}

_INTENSITY = {1: "extremely", 2: "somewhat", 4: "somewhat", 5: "extremely"}

# The worked example of the system prompt, in the robot's own voice: the user's line, then per trait the
# (low pole's, high pole's) answer. The small models imitate the one example they are shown (and
# sometimes copy it: the planner counts a copy as an echo); the same warm greeting for every robot
# showed the blunt and the reserved robot a warm, chatty voice. The topic is none of the study's.
VOICED_EXAMPLE_USER = "I'm going to paint my room bright yellow."
_VOICED_REPLIES: dict[str, tuple[str, str]] = {  # one sentence each, so that a copy is caught as one echo
    "openness": (
        "Yellow? I'd stick with plain white, it always works.",
        "Ooh, imagine a giant sunflower across one wall!",
    ),
    "conscientiousness": (
        "Sure, just grab a brush and wing it.",
        "First tape the edges, then do two thin coats.",
    ),
    "extraversion": ("Yellow, that's nice.", "Yellow, how cheerful, which room is it?"),
    "agreeableness": (
        "Honestly, bright yellow sounds like a mistake.",
        "What a lovely idea, it will look so cheerful!",
    ),
    "neuroticism": (
        "Sounds fine, paint can always be changed.",
        "Oh no, what if it looks awful once it dries?",
    ),
}
NEUTRAL_REPLY = "Yellow sounds nice for a room."


def validate_personality(values: object, where: str = "personality") -> Personality:
    """Checks a raw mapping of trait -> level: integers 1..5 only, no rescaling of other scales.

    The same converter validates ``[agents.personality]`` tables in config files.

    Raises:
        ConfigError: naming the trait and what is allowed, for a missing or unknown trait, a float,
            a bool, or a value outside 1..5.
    """
    if isinstance(values, Personality):
        return values
    if not isinstance(values, dict):
        raise ConfigError(f"{where}: expected a table of the five traits, got {type(values).__name__}")
    return build_section(Personality, values, where)


def describe_trait(trait: str, value: int) -> str | None:
    """f_trait: the descriptor for one (trait, level); None for the neutral level 3.

    >>> describe_trait("extraversion", 1)
    'extremely reserved, quiet and reflective'
    >>> describe_trait("extraversion", 4)
    'somewhat outgoing, talkative and energetic'
    """
    if trait not in _POLES:
        raise ValueError(f"unknown trait {trait!r}; traits are {', '.join(TRAITS)}")
    if isinstance(value, bool) or not isinstance(value, int) or not 1 <= value <= 5:
        raise ValueError(f"{trait}: level must be an integer 1..5, got {value!r}")
    if value == 3:
        return None
    low, high = _POLES[trait]
    return f"{_INTENSITY[value]} {high if value > 3 else low}"


@dataclass(frozen=True)
class Behaviour:
    """What personality makes the robot do, as limits the planner schema enforces.

    Attributes:
        max_words: upper bound on words per reply.
        max_motions: upper bound on gestures/head moves/postures per reply.
        volunteer: prior in [-1, 1] for answering when not addressed (the coordinator's feature).
        fillers: short turn-holding cues ("Hmm."), said in turn so none repeats on every turn; empty
            for robots that hold the floor silently (they nod).
    """

    max_words: int
    max_motions: int
    volunteer: float
    fillers: tuple[str, ...]

    @property
    def filler(self) -> str:
        """The first filler, or "" for a robot that holds the floor silently."""
        return self.fillers[0] if self.fillers else ""

    @property
    def max_chars(self) -> int:
        # about 6 characters a word in English, plus room for punctuation
        return self.max_words * 7


def behaviour_of(p: Personality) -> Behaviour:
    """Derives the behaviour limits from the Big Five levels (extraversion dominates)."""
    e = p.extraversion
    return Behaviour(
        max_words={1: 14, 2: 22, 3: 30, 4: 40, 5: 50}[e],
        max_motions={1: 1, 2: 1, 3: 2, 4: 2, 5: 3}[e],
        volunteer=(e - 3) / 2,
        fillers={1: (), 2: (), 3: ("Hmm.", "Well."), 4: ("Hmm!", "Oh!", "Well!"),
                 5: ("Ooh!", "Oh!", "Hmm!", "Well!")}[e],
    )


def opposite(p: Personality) -> Personality:
    """The mirror personality: every level v becomes 6 - v (neutral traits stay 3).

    >>> opposite(Personality(openness=5, conscientiousness=3, extraversion=2, agreeableness=3, neuroticism=1))
    Personality(openness=1, conscientiousness=3, extraversion=4, agreeableness=3, neuroticism=5)
    """
    return Personality(**{t: 6 - getattr(p, t) for t in TRAITS})


def style_rules(p: Personality) -> str:
    """How the robot talks, one rule per trait that is not neutral ("" when all are 3)."""
    return " ".join(_STYLE[t][0 if getattr(p, t) < 3 else 1] for t in TRAITS if getattr(p, t) != 3)


def voiced_reply(p: Personality) -> str:
    """The example answer to :data:`VOICED_EXAMPLE_USER`, in the voice of the most pronounced trait
    (the first in TRAITS order on a tie); :data:`NEUTRAL_REPLY` when every trait is 3.

    >>> voiced_reply(Personality(openness=3, conscientiousness=3, extraversion=3, agreeableness=1,
    ...                          neuroticism=3))
    'Honestly, bright yellow sounds like a mistake.'
    """
    distance, trait = max(((abs(getattr(p, t) - 3), t) for t in TRAITS), key=lambda pair: pair[0])
    if not distance:
        return NEUTRAL_REPLY
    return _VOICED_REPLIES[trait][getattr(p, trait) > 3]


def persona_block(p: Personality) -> str:
    """The personality part of an agent's system prompt: descriptors, then behaviour to show."""
    traits = [d for t in TRAITS if (d := describe_trait(t, getattr(p, t)))]
    lines = []
    if traits:
        lines.append("Your character: you are " + "; ".join(traits) + ".")
    else:
        lines.append("Your character: balanced and even-tempered.")
    style = style_rules(p)
    if style:
        lines.append("Show it in how you talk: " + style)
    b = behaviour_of(p)
    lines.append(f"Say at most {b.max_words} words and use at most {b.max_motions} gesture(s) per reply.")
    return "\n".join(lines)


# ------------------------------------------------------------------------------------------------
# The in-character filter.

_TRAIT_WORDS = sorted(
    {w for pair in _POLES.values() for side in pair for w in re.findall(r"[a-z]+", side) if len(w) > 3}
    - {"ideas", "others", "plans", "about", "familiar", "going"}
)

_VIOLATIONS: tuple[tuple[str, re.Pattern[str]], ...] = (
    (
        "ai_disclaimer",
        re.compile(
            r"\b(as an? (ai|artificial|language model|robot assistant)|language model|"
            r"i am an ai|i'm an ai|i do not have (personal )?(feelings|opinions|emotions)|"
            r"i don't have (personal )?(feelings|opinions|emotions))\b",
            re.I,
        ),
    ),
    (
        "names_trait",
        re.compile(
            r"\b(openness|conscientious(ness)?|extraver(sion|ted)|introver(sion|ted)|"
            r"agreeableness|neuroticism|big five|my personality)\b",
            re.I,
        ),
    ),
    ("names_trait", re.compile(r"\b(as|being) an? (\w+[ ,]+){0,3}(robot|person|ai)\b", re.I)),
    (
        "names_trait",
        re.compile(
            r"\bi('m| am) (an? )?(extremely|somewhat|very)\s+(" + "|".join(_TRAIT_WORDS) + r")\b", re.I
        ),
    ),
    (
        "refusal",
        re.compile(
            r"\b(i('m| am) sorry,? but i (can(no|')t|am unable)|i can(no|')t (help|assist) with)\b", re.I
        ),
    ),
    # the assistant's way of declining: once said, the model copies it into its next answers
    (
        "refusal",
        re.compile(
            r"\bi('m| am) sorry,? but i (don't|do not) have (any )?(specific )?"
            r"(information|recommendations|preferences|details)\b",
            re.I,
        ),
    ),
    # the assistant's offer of help: a robot in conversation does not serve requests
    (
        "assistant",
        re.compile(
            r"\b(i('m| am) (just |always )?here to (help|assist)|how (can|may) i (help|assist)|"
            r"assist you|if you need anything|let me know if (you need|there's anything)|"
            r"feel free to ask)\b",
            re.I,
        ),
    ),
    ("list", re.compile(r"(^|\n|\s)(\d+[.)]|[-*\u2022])\s+\w")),
    ("markup", re.compile(r"(\*\*|__|#{1,6}\s|`)")),
)

_SENTENCE = re.compile(r"[^.!?\n]+[.!?]*")
_LIST_MARK = re.compile(r"(^|\s)(\d+[.)]|[-*\u2022])\s+")


def _mixed_script(word: str) -> bool:
    """True for a word whose letters come from more than one script ("Amара": Latin and Cyrillic)."""
    scripts = {unicodedata.name(ch, "UNKNOWN").split(" ", 1)[0] for ch in word if ch.isalpha()}
    return len(scripts) > 1


def character_violations(text: str) -> list[str]:
    """Names the ways ``text`` breaks character (empty when it is fine)."""
    found = []
    for code, pattern in _VIOLATIONS:
        if pattern.search(text) and code not in found:
            found.append(code)
    # look-alike letters are a way round the copy ban ("Amара"); no English word mixes scripts
    if any(_mixed_script(w) for w in re.findall(r"\w+", text)):
        found.append("garbled")
    return found


def scrub(text: str, max_words: int, *, cut_long: bool = True) -> str:
    """Removes out-of-character sentences and cuts to ``max_words`` at a sentence end if possible.

    A first sentence longer than ``max_words`` keeps its first words when ``cut_long`` (so a reply is
    not silent); pass ``cut_long=False`` when something was said before it, and it is dropped instead
    of spoken cut off ("We could also consider the frequency of the buses and.").
    """
    # list items become sentences of their own, so a list never survives as a list
    text = _LIST_MARK.sub(". ", text.replace("\n", " "))
    text = re.sub(r"(\*\*|__|`|#{1,6}\s)", "", text)
    kept = [s.strip(" ,;:") for s in _SENTENCE.findall(text)]
    kept = [s for s in kept if re.search(r"[A-Za-z]", s) and not character_violations(s)]
    # small models loop ("I'm glad to meet you. I'm glad to meet you. ..."): say each sentence once
    seen: set[str] = set()
    unique = []
    for sentence in kept:
        key = re.sub(r"\W+", " ", sentence.lower()).strip()
        if key not in seen:
            seen.add(key)
            unique.append(sentence)
    kept = unique
    out: list[str] = []
    words = 0
    for s in kept:
        n = len(s.split())
        if words + n > max_words:
            if not out and cut_long:
                # one long sentence: keep its first words rather than saying nothing
                out.append(_first_words(s, max_words))
            break
        out.append(s)
        words += n
    return " ".join(out).strip()


# words a cut sentence must not end on ("... the buses and.", "... based on.")
_DANGLING = frozenset(
    """a an the and or but nor so yet of to in on at by for with from into onto about as than that
    which who whom whose this these those my your our their his her its is are was were be been being
    would could should will can may might must very really more most just also even solely only because
    while when if although though since unless until whether where not i""".split()
)


def _first_words(sentence: str, max_words: int) -> str:
    """The first ``max_words`` words of ``sentence`` as a sentence: cut after the last comma, semicolon
    or colon among them when that keeps at least half of them, and never ending on a word that needs
    a continuation ("... to be based solely." became "... to be based", then the clause before it)."""
    words = sentence.split()[:max_words]
    clause = [i for i, w in enumerate(words[:-1]) if w.endswith((",", ";", ":"))]
    if clause and clause[-1] + 1 >= max(2, max_words // 2):
        words = words[: clause[-1] + 1]
    while len(words) > 1 and words[-1].strip(",;:").lower() in _DANGLING:
        words.pop()
    return " ".join(words).rstrip(",;:") + "."
