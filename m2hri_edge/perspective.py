"""Who speaks of whom: a user's first-person words told in the third person, said back in the second.

A small model copies the perspective it is shown: shown "My favourite colour is teal", a robot says it as
its own; shown "Ruth's favourite colour is teal" it speaks about Ruth; shown '"Your favourite colour is
teal."' it tells Ruth. Memory stores and reports what users said in the third person
(:func:`third_person`), and the planner says it back to them (:func:`fact_to_user`, :func:`second_person`).
English only, by rule.
"""

from __future__ import annotations

import re

# first-person words of a user's line, as a third person would report them
_FIRST_PERSON = (
    (re.compile(r"\bI'm\b|\bI am\b", re.I), "{who} is"),
    (re.compile(r"\bI've\b|\bI have\b", re.I), "{who} has"),
    (re.compile(r"\bI'd\b", re.I), "{who} would"),
    (re.compile(r"\bI'll\b", re.I), "{who} will"),
    (re.compile(r"\bmyself\b", re.I), "{who}"),
    (re.compile(r"\bmine\b", re.I), "{who}'s"),
    (re.compile(r"\bmy\b", re.I), "{who}'s"),
    (re.compile(r"\bme\b", re.I), "{who}"),
)
# a first-person word anywhere: what third_person rewrites
FIRST_PERSON = re.compile(r"\b(I|me|my|mine|myself)\b", re.I)


# an imperative that asks for something: "Suggest a hobby for me.", "Please recommend a film."
REQUEST = re.compile(r"^\W*(?:please\s+)?(?:suggest|recommend|tell|remind|pick|choose|name|give)\b", re.I)
# a question or request about the user: "What do I like?",
# "What should we eat tonight?", "Suggest a hobby for me."
_ABOUT_US = re.compile(r"\b(I|me|my|mine|myself|we|us|our)\b", re.I)
_SENTENCE = re.compile(r"[^.!?]+[.!?]*")


# a question's auxiliary before "I": "do I like" -> "does Ruth like"
_INVERTED = re.compile(r"\b(do|don't|am|have|haven't|was|did|didn't|can|could|will|would|should)\s+I\b", re.I)
# "I" then its verb, perhaps after adverbs: "I really love" -> "Ruth really loves"; the word "I" only, not
# the capital that opens "In", "It", "If" or a name put in before it ("Ines" became "Inesnes")
# adverbs between a subject and its verb, which the verb agrees across ("I really love", "the user now lives")
_ADVERBS = (r"(?:\s+(?:really|also|just|always|usually|often|never|mostly|absolutely|honestly|totally|"
            r"actually|still|now|sometimes|rarely|especially|truly|definitely|mainly|generally|normally|even))*")
_SUBJECT = re.compile(rf"\bI\b({_ADVERBS})(?:\s+([A-Za-z][A-Za-z']*))?")
_SAME_FORM = {
    "can",
    "could",
    "will",
    "would",
    "shall",
    "should",
    "may",
    "might",
    "must",
    "can't",
    "cannot",
    "won't",
    "wouldn't",
    "couldn't",
    "shouldn't",
    "did",
    "didn't",
    "was",
    "wasn't",
    "had",
    "hadn't",
}
# past forms that do not end in -ed: the same after any subject ("I grew up" -> "Ruth grew up")
_IRREGULAR_PAST = frozenset("""grew went came saw took made got gave told said knew thought found left felt
    became began ran wrote drove bought brought ate drank met sang swam spoke broke chose fell flew forgot
    held kept lost paid sat slept spent stood taught understood won wore""".split())
# irregular third-person forms, after "I" and before it in a question ("am I" -> "is Ruth")
_VERB_FORMS = {"do": "does", "don't": "doesn't", "am": "is", "have": "has", "haven't": "hasn't", "go": "goes"}


def _third_person_verb(verb: str) -> str:
    low = verb.lower()
    if low in _VERB_FORMS:
        return _VERB_FORMS[low]
    if low in _SAME_FORM or low in _IRREGULAR_PAST or low.endswith("ed") or "'" in low:
        return verb
    if re.search(r"(s|sh|ch|x|z|o)$", low):
        return verb + "es"
    if re.search(r"[^aeiou]y$", low):
        return verb[:-1] + "ies"
    return verb + "s"


def introduction(name: str) -> re.Pattern[str]:
    """Someone saying they are ``name``: "I'm Ruth", "I am Ruth", "my name is Ruth", "call me Ruth"."""
    return re.compile(rf"\b(?:I'm|I am|my name is|call me)\s+{re.escape(name)}\b", re.I)


def third_person(text: str, who: str = "the user") -> str:
    """``text`` said by a user, with its first-person words turned into ``who`` and verbs to agree.

    A small model copies what it is shown: shown "My favourite colour is teal", a robot says it as
    its own favourite; shown "the user's favourite colour is teal", it tells the user. Verbs agree
    with ``who``, so that the report reads as one person telling about another.

    Example:
        >>> third_person("Hi, I'm Ruth. I really love teal. What do I like?", "Ruth")
        'Hi, this is Ruth. Ruth really loves teal. What does Ruth like?'
    """
    text = introduction(who).sub(f"this is {who}", text)
    for pattern, repl in _FIRST_PERSON:
        text = pattern.sub(repl.format(who=who), text)
    text = _INVERTED.sub(lambda m: f"{_VERB_FORMS.get(m[1].lower(), m[1])} {who}", text)

    def subject(m: re.Match[str]) -> str:
        verb = f" {_third_person_verb(m[2])}" if m[2] else ""
        return f"{who}{m[1]}{verb}"

    text = _SUBJECT.sub(subject, text)
    return text[:1].upper() + text[1:] if text else text


def display_name(user_id: str) -> str:
    """How a user id reads in a prompt: "ruth" -> "Ruth"; ids that are not a plain name stay as they are."""
    return user_id.capitalize() if re.fullmatch(r"[a-z]+", user_id) else user_id


_YOU_FORMS = (
    (re.compile(r"\bI'm\b|\bI am\b", re.I), "you're"),
    (re.compile(r"\bwas I\b", re.I), "were you"),
    (re.compile(r"\bam I\b", re.I), "are you"),
    (re.compile(r"\bI was\b", re.I), "you were"),
    (re.compile(r"\bI've\b", re.I), "you've"),
    (re.compile(r"\bI'd\b", re.I), "you'd"),
    (re.compile(r"\bI'll\b", re.I), "you'll"),
    (re.compile(r"\bmyself\b", re.I), "yourself"),
    (re.compile(r"\bmine\b", re.I), "yours"),
    (re.compile(r"\bmy\b", re.I), "your"),
    (re.compile(r"\bme\b", re.I), "you"),
    (re.compile(r"\bI\b"), "you"),
)
_BE_TO_YOU = {"is": "are", "was": "were", "has": "have", "does": "do"}


# a capitalized word and a comma that open the user's words are the robot addressed ("Nova, my dog ..."),
# unless it is one of these openers
_VOCATIVE = re.compile(r"^\s*(?:(?:hi|hey|hello|ok|okay|and|so),?\s+)?([A-Z][a-z]+),\s*")
_OPENERS = frozenset("well yes no oh so okay ok hi hey hello sorry thanks right now look honestly actually "
                     "also and but anyway please wow".split())


def without_vocative(said: str) -> str:
    m = _VOCATIVE.match(said)
    return said[m.end():] if m and m[1].lower() not in _OPENERS else said


def second_person(text: str) -> str:
    """The user's own first-person words as said back to them: "My dog is Pepper" -> "your dog is Pepper"."""
    for pattern, repl in _YOU_FORMS:
        text = pattern.sub(repl, text)
    return text


def fact_to_user(fact: str, who: str = "the user") -> str:
    """A fact about ``who`` as said to them: "The user's sister lives in Lyon" -> "your sister lives in Lyon".

    ``who`` is "the user" for a stored fact, or the user's name for a statement that names them
    ('Ruth said: "Ruth really loves teal"' -> "you told me you really love teal").
    """
    name = rf"\b{re.escape(who)}" if who != "the user" else r"\b[Tt]he user"
    fact = re.sub(name + r' said: "([^"]*)"', lambda m: f"you told me: {without_vocative(m[1])}", fact,
                  flags=re.I)
    fact = re.sub(name + r"'s\b", "your", fact, flags=re.I)
    fact = re.sub(name + r" (is|was|has|does)\b", lambda m: f"you {_BE_TO_YOU[m[1].lower()]}", fact,
                  flags=re.I)
    fact = re.sub(name + rf"({_ADVERBS})\s+([a-z]+s)\b", lambda m: f"you{m[1]} {_base_form(m[2])}", fact,
                  flags=re.I)
    fact = re.sub(name + r"\b", "you", fact, flags=re.I)
    return fact.rstrip(".") + "."


def _base_form(verb: str) -> str:
    """The form after "you" of a third-person verb: likes -> like, studies -> study, watches -> watch."""
    if verb.endswith("ies") and len(verb) > 4:
        return verb[:-3] + "y"
    if verb.endswith(("ches", "shes", "sses", "xes", "zzes", "oes")):
        return verb[:-2]
    if verb.endswith("s") and not verb.endswith("ss"):
        return verb[:-1]
    return verb


def capitalized(text: str) -> str:
    return text[:1].upper() + text[1:]


def asks_about_user(words: str) -> bool:
    """True for a question or request that concerns the user: first person and a question mark, or an
    imperative asking for a suggestion. Recall ranks such a question by the kind of preference it asks
    for, and the planner's memory check applies to its answer."""
    return bool(_ABOUT_US.search(words)) and (words.rstrip().endswith("?") or bool(REQUEST.match(words)))


def stated_sentences(text: str) -> list[str]:
    """The sentences of ``text`` that are not questions: a
    question asks about facts, it does not state them."""
    return [s for raw in _SENTENCE.findall(text) if (s := raw.strip()) and not s.endswith("?")]
