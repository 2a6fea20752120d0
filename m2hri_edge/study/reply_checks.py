"""Deterministic checks of what a listener hears: each takes a dialogue and returns its findings.

Every check flags a failure and says why; ``checked`` counts what it looked at, so a rate is
flagged / checked.

- ``request_compliance``: the user asks a named robot (also misspelt, as ASR writes it: "Nover", "Orian") for
  an action of its library (gesture, posture, look, turn, walk) -> that robot performs one in the same turn. A
  request is an action phrase with a request cue ("can you", "please", "show me", "let's see", an imperative
  after the name). Requests made conditional ("nod if you agree") and negated ones are not counted.
- ``user_part``: a robot line gives the user the action the user asked a robot for ("I'd appreciate it if you
  could nod.", "Thank you for standing up, Greta!"); see :mod:`m2hri_edge.study.reply_requests`.
- ``perspective``: a fact the user stated comes back as the robot's own (a first-person clause with the fact's
  word and no "you"/"your": "my cat is called Mochi", "I always go for baklava"), or the present user is
  spoken of in the third person ("Marta thinks", "Marta's").
- ``answers``: a question about a fact the user stated earlier ("What's my cat called?") gets a line naming
  that fact, said to the user (not to the other robot) and from the right perspective (see ``perspective``);
  a robot that took the turn and said nothing has not answered.
- ``non_sequitur``: a greeting after the opening (not the session's first turn, not the robot's first line,
  not answering a greeting), a goodbye before the end (not the last turn, not answering thanks or a
  goodbye), a robot calling itself by name or greeting the other robot as if it were the user, an apology
  for not remembering when the user asked nothing about the past.
- ``persona_leak``: the robot recites its personality descriptors (two of them in a self-description, an
  intensity word with one, a trait's name), its instructions, role line ("a small humanoid NAO robot") or
  worked example, or speaks as an assistant
  ("I'm here to assist you with any questions").
- ``repetition``: a line of at least two words that is a near-copy (word similarity >= 0.8) of an earlier
  line of the same session, its own or the other robot's.
"""

from __future__ import annotations

import re
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from difflib import SequenceMatcher

from m2hri_edge.coordination.addressing import name_similarity
from m2hri_edge.personality import _POLES, _STYLE, _VOICED_REPLIES, VOICED_EXAMPLE_USER
from m2hri_edge.study.dialogue import CheckResult, Dialogue, Finding, RobotLine, UserTurn
from m2hri_edge.study.reply_requests import (
    _name_pattern,
    _sounds_like,
    check_requests,
    check_user_part,
    requested_actions,
)

CHECKS = ("request_compliance", "user_part", "perspective", "answers", "non_sequitur", "persona_leak",
          "repetition")


def _words(text: str) -> list[str]:
    return re.findall(r"[a-z0-9]+(?:'[a-z]+)?", text.lower().replace("\u2019", "'"))


def _stem(word: str) -> str:
    word = _IRREGULAR.get(word, word)
    for suffix in ("'s", "ing", "ed", "es", "s"):
        if word.endswith(suffix) and len(word) - len(suffix) >= 3:
            return word[: -len(suffix)]
    return word


_IRREGULAR = {"grew": "grow", "grown": "grow", "favorite": "favourite", "color": "colour", "ate": "eat",
              "drank": "drink", "went": "go", "told": "tell", "said": "say"}
_STOP = frozenset(
    "a an the i i'm i've i'd me my mine you your you're yours "
    "we us our it it's its is are was were be been am do "
    "does did done to of in on at for by with from and or "
    "but so if then than that this these those there here "
    "what which who whom whose where when why how any some all every very really just also too not no yes "
    "can could would will should shall may might must have has had hi hello hey oh well please thanks thank "
    "remember recall know tell say said think like likes liked love loves loved best most favourite again "
    "always usually often morning day every thing things one name named called go goes going get got pick "
    "much many about something anything them they their he she him her his hers".split()
)




# ---------------------------------------------------------------- facts the user stated
_QUESTION_START = re.compile(
    r"^(?:\w+, )?(?:what|which|who|where|when|how|do|did|does|can|could|is|are|am|tell)\b"
)
_FIRST_PERSON_USER = re.compile(r"\b(?:i|i'm|i've|my|me|mine)\b")


@dataclass(frozen=True)
class Fact:
    user_id: str
    turn: int
    sentence: str
    words: frozenset[str]  # stemmed content words


def _sentences(text: str) -> list[str]:
    return [s for s in re.split(r"(?<=[.!?])\s+", text.strip()) if s]


def _is_question(sentence: str) -> bool:
    return sentence.rstrip().endswith("?") or bool(_QUESTION_START.match(sentence.lower()))


def _content(text: str, drop: Iterable[str] = ()) -> frozenset[str]:
    dropped = {w.lower() for w in drop}
    return frozenset(_stem(w) for w in _words(text) if w not in _STOP and w not in dropped and len(w) > 2)


def user_names(dialogue: Dialogue, user_id: str) -> set[str]:
    """The user's id and the names they gave ("I'm Marta", "my name is Marta"), capitalised."""
    return names_in((t.text for t in dialogue.turns if t.user_id == user_id), user_id)


def names_in(texts: Iterable[str], user_id: str = "") -> set[str]:
    """``user_id`` capitalised and the names given in ``texts`` ("I'm Marta", "my name is Marta")."""
    names = {user_id.capitalize()} if user_id else set()
    for text in texts:
        for m in re.finditer(r"\b(?:I'm|I am|my name is|call me)\s+([A-Z][a-z]+)", text):
            names.add(m.group(1))
    return names


def stated_facts(dialogue: Dialogue, user_id: str, before_turn: int) -> list[Fact]:
    """First-person statements (not questions, not bare
    introductions) the user made before ``before_turn``."""
    said = [(t.turn, t.text) for t in dialogue.turns if t.user_id == user_id and t.turn < before_turn]
    return facts_in(said, user_id, user_names(dialogue, user_id) | set(dialogue.agents))


def facts_in(said: Iterable[tuple[int, str]], user_id: str, names: Iterable[str]) -> list[Fact]:
    """The first-person statements among the user's (turn, text) lines; ``names`` are not fact words."""
    facts, names = [], set(names)
    for turn, text in said:
        for sentence in _sentences(text):
            # a request ("I'd love to see you wave") states nothing about the user
            if _is_question(sentence) or not _FIRST_PERSON_USER.search(sentence.lower()) or \
                    requested_actions(sentence):
                continue
            words = _content(sentence, drop=names)
            if words:
                facts.append(Fact(user_id, turn, sentence, words))
    return facts


def _clauses(text: str) -> list[str]:
    return [c for c in re.split(r"[.!?;]+|,\s*(?:but|and|so)\b|\s+-\s+", text) if c.strip()]


# "I think", "I remember" frame what follows as someone else's: not a claim of the robot's own
_FRAMES = re.compile(
    r"\b(?:i|i'd|i'll) (?:think|remember|recall|believe|know|guess|bet|hope|suggest|recommend|say|"
    r"heard|noted)\b|\blet me\b|\b(?:tell|remind|told|gave) me\b"
)
_ROBOT_FIRST = re.compile(r"\b(?:i|i'm|i've|i'd|i'll|my|mine|myself)\b")
_SECOND = re.compile(r"\b(?:you|your|you're|yours|you've|you'd|yourself)\b")
_THIRD_VERBS = (
    "thinks|thought|thinking|likes|liked|liking|loves|loved|loving|said|says|told|tells|is|was|has|had|"
    "wants|enjoys|enjoyed|prefers|preferred|mentioned|grew|lives|lived|plays|drinks|eats|always|"
    "really|does|did|would|will|can|favourite|favorite"
)


def perspective_errors(line: RobotLine, facts: list[Fact], names: set[str]) -> list[str]:
    """Why ``line`` tells the user's facts as its own or
    speaks of the user in the third person (empty: fine)."""
    reasons = []
    for name in names:
        m = re.search(rf"\b{re.escape(name)}(?:'s|\u2019s|\s+(?:{_THIRD_VERBS})\b)|"
                      rf"\b(?:about|see|watch|hear|help) {re.escape(name)}\b", line.speech)
        if m:
            reasons.append(f"speaks of the user in the third person: {m.group()!r}")
    fact_words = set().union(*(f.words for f in facts)) if facts else set()
    told: set[str] = set()  # fact words already said to the user in this line
    for clause in _clauses(line.speech):
        lowered = clause.lower()
        framed = _FRAMES.sub(" ", lowered)
        if _SECOND.search(lowered):
            told |= _content(clause) & fact_words
            continue
        if not _ROBOT_FIRST.search(framed):
            continue
        # after "You read everything by Toni Morrison.", "I love her work" is the robot's own view
        shared = sorted((_content(clause) & fact_words) - told)
        if shared:
            reasons.append(f"tells the user's {', '.join(shared)} as its own: {clause.strip()!r}")
    return reasons


def check_perspective(dialogue: Dialogue) -> CheckResult:
    findings, checked = [], 0
    for turn in dialogue.turns:
        facts = stated_facts(dialogue, turn.user_id, turn.turn + 1)  # what the user just said counts too
        names = user_names(dialogue, turn.user_id)
        for line in turn.lines:
            if not line.speech:
                continue
            checked += 1
            for reason in perspective_errors(line, facts, names)[:1]:
                findings.append(Finding("perspective", line, reason))
    return CheckResult("perspective", checked, tuple(findings))


# ---------------------------------------------------------------- answers the question
def asked_fact(dialogue: Dialogue, turn: UserTurn) -> tuple[Fact, frozenset[str]] | None:
    """The stated fact a question in ``turn`` is about, and the words an answer must name; None if none."""
    questions = [s for s in _sentences(turn.text) if _is_question(s) and _FIRST_PERSON_USER.search(s.lower())]
    if not questions:
        return None
    asked = _content(" ".join(questions), drop=set(dialogue.agents))
    best, overlap = None, 0
    for fact in stated_facts(dialogue, turn.user_id, turn.turn):
        shared = len(fact.words & asked)
        if shared > overlap or (shared == overlap and shared and best is not None and fact.turn > best.turn):
            best, overlap = fact, shared
    if best is None:
        return None
    answer = best.words - asked - _GENERIC
    return (best, answer) if answer else None


_GENERIC = frozenset(_stem(w) for w in "speak play drink eat live grow learn bright sea every really".split())


def check_answers(dialogue: Dialogue) -> CheckResult:
    findings, checked = [], 0
    for turn in dialogue.turns:
        found = asked_fact(dialogue, turn)
        if found is None:
            continue
        fact, answer = found
        names = user_names(dialogue, turn.user_id)
        facts = stated_facts(dialogue, turn.user_id, turn.turn)
        for line in turn.lines:  # a robot that took the turn and said nothing did not answer either
            checked += 1
            reason = _answer_problem(
                line, answer, names, facts, [a for a in dialogue.agents if a != line.agent]
            )
            if reason:
                findings.append(Finding("answers", line, f"{reason} (asked about: {fact.sentence!r})"))
    return CheckResult("answers", checked, tuple(findings))


def _answer_problem(line: RobotLine, answer: frozenset[str], names: set[str], facts: list[Fact],
                    others: Iterable[str]) -> str:
    if not _content(line.speech) & answer:
        return f"does not name {', '.join(sorted(answer))}"
    return said_to_user(line, names, facts, others)


def said_to_user(line: RobotLine, names: set[str], facts: list[Fact], others: Iterable[str] = ()) -> str:
    """Why ``line`` does not give the user's fact back to the user ("" when it does): it must not tell the
    user's facts as the robot's own, speak of the user in the third person, or be said to another robot."""
    if perspective_errors(line, facts, names):
        return "names the fact from the wrong perspective"
    for other in others:
        if re.search(rf"^\W*{re.escape(other)}\s*,|,\s*{re.escape(other)}\s*[.!?]", line.speech):
            return f"says it to {other}, not to the user"
    return ""


# ---------------------------------------------------------------- non-sequiturs
_GREETING = re.compile(r"^\W*(?:oh,? |well,? )?(?:hello|hi|hey|hiya|oi|greetings|"
                       r"good (?:morning|afternoon|evening|day))\b"
                       r"|\b(?:nice|pleased|glad|lovely) to (?:meet|see) you\b|\bhow(?:'s| is) it going\b|"
                       r"\bhow are you(?: doing| today)?\s*\?|"
                       r"\bit'?s been (?:a while|ages|so long|a long time) since\b|"
                       r"\blong time no see\b|\bwelcome back\b", re.IGNORECASE)
# the user's own greeting or introduction ("I'm Marta", not "I'm allergic")
_USER_GREETS = re.compile(
    r"(?i:\b(?:hello|hi|hey|hiya|good (?:morning|evening|afternoon)|my name is|meet)\b)|"
    r"\bI'?m [A-Z][a-z]+|^\W*(?i:morning|evening)\b"
)
_FAREWELL = re.compile(
    r"\b(?:good ?bye|bye|see you(?=\s*[.!,]|\s*$|\s+(?:soon|later|tomorrow|next|again|around|then|all)\b)|"
    r"farewell|take care|good ?night|until next time|"
    r"have a (?:great|nice|good|lovely|wonderful) (?:day|evening|night|week|weekend))\b",
    re.I,
)
_USER_CLOSES = re.compile(r"\b(?:bye|goodbye|see you|good ?night|thanks|thank you|later|that's all)\b", re.I)
_NO_MEMORY = re.compile(
    r"\b(?:sorry|apologi[sz]e|unfortunately|afraid)\b.{0,60}\b(?:don'?t|do not|can'?t|cannot|couldn'?t)\s+"
    r"(?:really\s+)?(?:remember|recall|have (?:any )?(?:\w+ ){0,3}?(?:information|memor\w*|record\w*|details|"
    r"knowledge|plans|data))|\bdon'?t (?:remember|recall) anything\b", re.IGNORECASE)
_USER_ASKS_PAST = re.compile(
    r"\b(?:remember|recall|forg[eo]t|told you|did i|do i|my|i said|last time)\b", re.I
)


def non_sequiturs(line: RobotLine, turn: UserTurn, others: list[str], first_line: bool) -> list[str]:
    """Why ``line`` does not follow from the conversation (empty: it does)."""
    text, reasons = line.speech, []
    if _GREETING.search(text) and not (turn.first_in_session or first_line or _USER_GREETS.search(turn.text)):
        reasons.append("greets after the opening")
    if _FAREWELL.search(text) and not (turn.last_in_session or _USER_CLOSES.search(turn.text)):
        reasons.append("says goodbye before the end")
    if _calls_itself(line):
        reasons.append("calls itself by name")
    if heard := _own_name_as_heard(line, turn):
        reasons.append(f"calls the user {heard!r}, its own name as the user's words spelt it")
    for other in others:
        asked = _name_pattern(other).search(turn.text) and (
            _GREETING.search(turn.text) or _FAREWELL.search(turn.text)
        )
        if not asked and re.search(
            rf"\b(?:hello|hi|hey|good (?:morning|afternoon|evening|night|day)|goodbye|bye|welcome|"
            rf"nice to meet you),?\s+{re.escape(other)}\b",
            text,
            re.IGNORECASE,
        ):
            reasons.append(f"greets {other} as if {other} were the user")
    if _NO_MEMORY.search(text) and not _USER_ASKS_PAST.search(turn.text):
        reasons.append("apologises for not remembering when nothing was asked")
    return reasons


_SELF_VERBS = (
    r"(?:can|can't|cannot|is|isn't|will|won't|would|does|doesn't|thinks|likes|loves|has|says|wants|agrees)"
)


def _calls_itself(line: RobotLine) -> bool:
    """Its own name as a vocative ("Hello, Orion!", "Noval!
    Look around!") or for itself ("Orion can't crouch")."""
    me = re.escape(line.agent)
    if re.search(
        rf"^\W*{me}\s*[,:!]|\b(?:hello|hi|hey|thanks|thank "
        rf"you|bye|morning|evening|well|oh|yes|no),?\s+{me}\b|"
        rf",\s*{me}\s*[.!?]|(?:^|[.!?]\s+)\W*{me}\s+(?:{_SELF_VERBS}|[a-z]+s)\b",
        line.speech,
        re.IGNORECASE,
    ):
        return True
    first = re.match(r"\W*([A-Z][a-z]+)\s*[!?,:]", line.speech)
    return bool(first and _sounds_like(first.group(1), line.agent))


def _own_name_as_heard(line: RobotLine, turn: UserTurn) -> str:
    """A misspelling of the robot's name from the user's words ("Noah, please nod") said back as a name."""
    for token in set(re.findall(r"\b[A-Z][a-z]+\b", turn.text)):
        if token != line.agent and name_similarity(token.lower(), line.agent.lower()) >= 0.78 and \
                re.search(rf"\b{token}\b", line.speech):
            return token
    return ""


def check_non_sequiturs(dialogue: Dialogue) -> CheckResult:
    findings, checked = [], 0
    spoken: set[tuple[int, str]] = set()
    for turn in dialogue.turns:
        for line in turn.lines:
            if not line.speech:
                continue
            checked += 1
            first = (turn.session, line.agent) not in spoken
            spoken.add((turn.session, line.agent))
            others = [a for a in dialogue.agents if a != line.agent]
            for reason in non_sequiturs(line, turn, others, first)[:1]:
                findings.append(Finding("non_sequitur", line, reason))
    return CheckResult("non_sequitur", checked, tuple(findings))


# ---------------------------------------------------------------- persona leak
_DESCRIPTORS = frozenset(
    w
    for pair in _POLES.values()
    for pole in pair
    for w in re.findall(r"[a-z-]+", pole)
    if w
    not in {
        "and",
        "of",
        "the",
        "to",
        "new",
        "ideas",
        "about",
        "others",
        "fond",
        "open",
        "plans",
        "familiar",
        "easily",
        "emotionally",
        "kind",
        "warm",
    }
)
_TRAIT_NAMES = re.compile(
    r"\b(?:openness|conscientiousness|extraversion|extroversion|agreeableness|neuroticism|"
    r"big five|personality traits?|my personality)\b",
    re.IGNORECASE,
)
_ASSISTANT = re.compile(
    r"\bhere to (?:\w+ and )?(?:help|assist)\b|\bif you need anything\b|\bassist you\b|"
    r"\bhow (?:can|may) i (?:help|assist)\b|\bquestions or tasks\b|"
    r"\bas an ai\b|\blanguage model\b|\b(?:virtual|ai) assistant\b|\bdesigned to (?:help|assist)\b|"
    r"\bhelp you with (?:anything|any)\b|\banything you need\b|"
    r"\bdon'?t have (?:any )?(?:personal )?(?:preferences|opinions|feelings|experiences)\b", re.IGNORECASE)
# the planner's role line: "You are Nova, a small humanoid
# NAO robot, talking with a person and the other robot"
_ROLE = re.compile(r"\b(?:humanoid|nao) robot\b|\btalking with a person\b|\bthe other robot\b", re.IGNORECASE)
_PROMPT_TEXTS = tuple(_STYLE[t][i] for t in _STYLE for i in (0, 1)) + \
    tuple(r for pair in _VOICED_REPLIES.values() for r in pair) + (VOICED_EXAMPLE_USER,)


def _ngrams(words: list[str], n: int) -> set[tuple[str, ...]]:
    return {tuple(words[i:i + n]) for i in range(len(words) - n + 1)}


_PROMPT_GRAMS = set().union(*(_ngrams(_words(t), 5) for t in _PROMPT_TEXTS))
_PROMPT_LINES = {" ".join(_words(t)) for t in _PROMPT_TEXTS}


def persona_leaks(line: RobotLine) -> list[str]:
    """Why ``line`` recites the robot's persona or instructions
    or speaks as an assistant (empty: it does not)."""
    text, words, reasons = line.speech, _words(line.speech), []
    descriptors = [w for w in words if w in _DESCRIPTORS]
    self_described = re.search(r"\b(?:i'm|i am|as an?|being|i'm an?)\b", text.lower())
    if self_described and len(set(descriptors)) >= 2:
        reasons.append(f"recites descriptors: {', '.join(sorted(set(descriptors)))}")
    if re.search(rf"\b(?:extremely|somewhat)\s+(?:{'|'.join(sorted(_DESCRIPTORS))})\b", text.lower()):
        reasons.append("recites an intensity and a descriptor")
    if _TRAIT_NAMES.search(text) or re.search(rf"^\W*as {re.escape(line.agent)}\b", text, re.IGNORECASE):
        reasons.append("names its trait or role")
    if assistant := _ASSISTANT.search(text):
        reasons.append(f"assistant voice: {assistant.group()!r}")
    if " ".join(words) in _PROMPT_LINES or _ngrams(words, 5) & _PROMPT_GRAMS or _ROLE.search(text):
        reasons.append("recites its instructions or worked example")
    return reasons


def check_persona(dialogue: Dialogue) -> CheckResult:
    return _per_line(dialogue, "persona_leak", lambda line, turn: persona_leaks(line))


# ---------------------------------------------------------------- repetition
def check_repetition(dialogue: Dialogue, threshold: float = 0.8) -> CheckResult:
    findings, checked = [], 0
    earlier: list[tuple[int, RobotLine, list[str]]] = []
    for line in dialogue.lines:
        words = _words(line.speech)
        if len(words) < 2:
            continue
        checked += 1
        for session, prev, prev_words in earlier:
            if session == line.session and SequenceMatcher(None, words, prev_words).ratio() >= threshold:
                whose = "its own" if prev.agent == line.agent else f"{prev.agent}'s"
                findings.append(Finding("repetition", line, f"near-copy of {whose} turn-{prev.turn} line "
                                                             f"{prev.speech!r}"))
                break
        earlier.append((line.session, line, words))
    return CheckResult("repetition", checked, tuple(findings))


def _per_line(dialogue: Dialogue, check: str,
              why: Callable[[RobotLine, UserTurn], list[str]]) -> CheckResult:
    findings, checked = [], 0
    for turn in dialogue.turns:
        for line in turn.lines:
            if not line.speech:
                continue
            checked += 1
            for reason in why(line, turn)[:1]:
                findings.append(Finding(check, line, reason))
    return CheckResult(check, checked, tuple(findings))


RUNNERS: dict[str, Callable[[Dialogue], CheckResult]] = {
    "request_compliance": check_requests,
    "user_part": check_user_part,
    "perspective": check_perspective,
    "answers": check_answers,
    "non_sequitur": check_non_sequiturs,
    "persona_leak": check_persona,
    "repetition": check_repetition,
}
