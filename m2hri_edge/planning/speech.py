"""What a reply says, checked and mended: echoes, the use of what was remembered, the user's perspective.

The planner calls these on each speech action before it is said: sentences that copy the conversation
are dropped, memory words are looked for in answers about the user, spellings of remembered words
follow the user's, and a remembered preference said as the robot's own is turned back to the user.
"""

from __future__ import annotations

import re
from collections.abc import Sequence

from m2hri_edge.memory import stem, tokenize
from m2hri_edge.perspective import FIRST_PERSON, fact_to_user, introduction
from m2hri_edge.planning.stream import without_cut_sentence
from m2hri_edge.types import Action


def echoed(raw: str) -> bool:
    """True when the model's raw reply had speech (which must then have been removed as echoes)."""
    return '"speak"' in raw


def action_without_cut_sentence(action: Action, max_chars: int) -> Action | None:
    if action.name != "speak":
        return action
    text = without_cut_sentence(str(action.params["text"]), max_chars)
    return Action("speak", {"text": text}) if text else None


def speaks_of_itself(speech: str, name: str) -> list[str]:
    """["own_name"] when a sentence of ``speech`` has the robot's own ``name`` as its subject ("Orion cheers
    for our team!"): a robot speaks of itself as "I"."""
    if name and re.search(rf"(?:^|[.!?]\s+)\W*{re.escape(name)}\s+(?:is|was|has|can|will|[a-z]+s)\b", speech):
        return ["own_name"]
    return []


def claims_name(sentence: str, name: str) -> bool:
    """True when ``sentence`` introduces the speaker as ``name`` ("I'm Priya.")."""
    return bool(name) and introduction(name).search(sentence) is not None


# "my <word>" the robot may say after the user did: its own name and favourites are its to tell
_OWN_ANYWAY = frozenset({"name", "favourite", "favorite", "fave", "own"})


_MY_WORD = re.compile(r"\bmy\s+([a-z]+)", re.I)


def claims_users_own(sentence: str, said: str) -> bool:
    """True when ``sentence`` tells as the robot's own what the user just said was theirs: told "My dog
    died yesterday.", a robot may answer "Oh no, my dog passed away yesterday."

    >>> claims_users_own("Oh no, my dog passed away.", "My dog died yesterday.")
    True
    >>> claims_users_own("My name is Nova.", "Hi, my name is Ruth.")
    False

    Only the user's statements count: asked "What do I like to do in my free time?", a robot that
    answers "I like chess in my free time." is answering with the question's words (then told as the
    user's, :func:`as_said_to_user`), not claiming it.
    """
    statements = " ".join(x for x in split_sentences(said) if not x.rstrip().endswith("?"))
    theirs = {w.lower() for w in _MY_WORD.findall(statements)} - _OWN_ANYWAY
    return bool(theirs) and any(w.lower() in theirs for w in _MY_WORD.findall(sentence))


def drop_echoed_sentences(action: Action, previous: Sequence[str], user: str = "", asked: str = "",
                          keys: frozenset[str] = frozenset(),
                          said_before: Sequence[str] = ()) -> Action | None:
    """The speech without the sentences that copy an earlier line, or that take the user's
    introduction as the robot's own ("I'm Priya." in reply to "Nova, Orion, I'm Priya."), or what the
    user said was theirs (:func:`claims_users_own`, against the user's words ``asked``).

    A sentence that says one of the memory words ``keys`` is not a copy of the user's question
    ``asked``: "I like to play chess in my free time." answers "What do I like to do in my free time?"
    with what was remembered, though most of its words are the question's. Nor is it a copy of what a
    robot said in a recalled episode (``said_before``): "Hiking sounds like a fun way to relax." said
    again is the memory used; "What's your favorite camera model?" said again is a robot repeating itself,
    and so is the last sentence of a recalled reply that was cut short.
    """
    if action.name != "speak":
        return action
    sentences = split_sentences(str(action.params["text"]))
    # sentence against sentence: a copied question inside a longer line is still a copy
    earlier = [s for line in previous for s in split_sentences(line.split(":", 1)[-1])] + list(previous)
    question = {asked.strip(), *split_sentences(asked)} if asked and keys else set()
    besides = [e for e in earlier if e.split(":", 1)[-1].strip() not in question] if question else earlier

    # labelled, as is_echo reads every line: a sentence's own colon ("the most: the views") is not a label
    recalled = [f"said: {s}" for line in said_before for s in split_sentences(line.split(":", 1)[-1])]
    cut = [s for s in recalled if s.endswith("…")]  # where the episode's reply was cut: half a sentence

    def copied(sentence: str) -> bool:
        if uses_memory(sentence, keys):
            return is_echo(sentence, besides if question else earlier) or is_echo(sentence, cut)
        return is_echo(sentence, earlier) or is_echo(sentence, recalled)

    kept = [s for s in sentences
            if not copied(s) and not claims_name(s, user) and not claims_users_own(s, asked)]
    if len(kept) == len(sentences):
        return action
    return Action("speak", {"text": " ".join(kept)}) if kept else None


def spoken_lines(lines: Sequence[str]) -> list[str]:
    """The words of conversation lines, without their ``Speaker:`` labels."""
    return [t for line in lines if (t := line.split(": ", 1)[-1].strip())]


def split_sentences(text: str) -> list[str]:
    """The sentences of ``text``, each with its end mark, stripped."""
    return [s.strip() for s in re.findall(r"[^.!?]+[.!?]*", text) if s.strip()]


def is_echo(speech: str, previous: Sequence[str], threshold: float = 0.6) -> bool:
    """True when ``speech`` mostly repeats one of the previous lines (word overlap, Jaccard)."""
    words = set(re.findall(r"[a-z']+", speech.lower()))
    if len(words) < 3:
        return False
    for line in previous:
        other = set(re.findall(r"[a-z']+", line.lower().split(":", 1)[-1]))
        if other and len(words & other) / len(words | other) >= threshold:
            return True
    return False


def memory_focus(stated: Sequence[str], relevance: Sequence[float], margin: float, floor: float) -> list[str]:
    """The statements within ``margin`` of the one nearest the question, nearest first (the order the
    second try names them in); [] when the nearest is below ``floor`` or the relevance is missing."""
    if not relevance or len(relevance) != len(stated) or (best := max(relevance)) < floor:
        return []
    near = sorted(((r, i) for i, r in enumerate(relevance) if r >= best - margin), reverse=True)
    return [stated[i] for _, i in near]


def _key(token: str) -> str:
    # "hike" and "hiking" both become "hik" (the lexical stemmer leaves the e)
    return token[:-1] if len(token) > 3 and token.endswith("e") else token


# how a preference is held, or what kind of thing it is about, rather than what it is: never what shows a
# reply used a memory ("What kind of food do you fancy?" names the food fact's kind, not its ramen)
_HOLDING = frozenset(_key(stem(w)) for w in """favourite favorite like love enjoy prefer spend weekend
    time every day always usually often named name said listen user big fan lot kind type sort food dish
    meal drink colour color music song genre band activity hobby sport game animal pet film movie show
    book place""".split())


def memory_words(stated: Sequence[str], words: str, names: Sequence[str] = ()) -> frozenset[str]:
    """Stems of the content words of ``stated`` that the user's ``words`` and ``names`` do not contain.

    For "What should we eat tonight?" and "Ines's favourite food is ramen": {"ramen"}.
    """
    own = {_key(t) for t in tokenize(words)} | {_key(t) for n in names for t in tokenize(n)}
    keys = {_key(t) for s in stated for t in tokenize(s)}
    return frozenset(k for k in keys if len(k) >= 3 and k not in own and k not in _HOLDING)


# endings that make another English word of a memory word ("painter", "climbs", "greener"): a longer word
# that ends otherwise is the memory word misspelt ("biryania" for "biryani")
_WORD_ENDINGS = frozenset("s es 's ed er ers est ing ings ly y ies al ic ish".split())


_SPOKEN_WORD = re.compile(r"[A-Za-z]+(?:'[a-z]+)?")


def respell(speech: str, stated: Sequence[str]) -> str:
    """``speech`` with memory words it misspelt written as the memories spell them.

    A word of ``speech`` that begins with a word of five letters or more from ``stated`` and adds one
    or two letters that are no English ending is that word misspelt ("biryania" for "biryani"), which
    the text-to-speech would say as written.
    """
    known = {w.casefold(): w for s in stated for w in _SPOKEN_WORD.findall(s) if len(w) >= 5}
    if not known:
        return speech

    def fix(m: re.Match[str]) -> str:
        word = m.group(0)
        low = word.casefold()
        for k, spelt in known.items():
            if (low != k and low.startswith(k) and len(low) - len(k) <= 2
                    and low[len(k):] not in _WORD_ENDINGS):
                return spelt[0].upper() + spelt[1:] if word[0].isupper() else spelt
        return word

    return _SPOKEN_WORD.sub(fix, speech)


# the user's preference in the robot's mouth: "Yes, I remember my favourite colour is turquoise."
_MY_PREFERENCE = re.compile(r"\b(my)(?= (?:very )?"
                            r"(?:favourite|favorite|fave|free time|spare time|hobby|hobbies|weekends?)\b)",
                            re.I)


_PREFER_VERBS = r"(?:like|love|enjoy|adore|prefer)\b"


_I_PREFER = re.compile(r"\b(I)(?= (?:really |just |absolutely )?" + _PREFER_VERBS + ")")


_SHARED = re.compile(r"\b(too|also|as well|either|both)\b", re.I)


_ASKS_OWN = re.compile(r"\bI (?:really |most |best )?" + _PREFER_VERBS)


def as_said_to_user(speech: str, keys: frozenset[str], asked: str = "") -> str:
    """``speech`` with a remembered preference of the user told as the user's, not the robot's.

    Small models answer "Do you remember my favourite colour?" with "Yes, I remember my favourite
    colour is turquoise.": the user's words in the first person. In a sentence that says a memory word
    (``keys``, as :func:`memory_words`), a preference held as "my favourite ...", "my free time" and the like
    becomes "your ...", and "I like" (love, enjoy, adore, prefer) becomes "you like" there or when
    the user's question ``asked`` holds its own preference that way. A sentence that shares it
    ("I love jazz too!") is the robot's own and is kept.
    """
    mirrored = bool(_ASKS_OWN.search(asked))
    if not keys or not (mirrored or _MY_PREFERENCE.search(speech)):
        return speech

    def turn(sentence: str) -> str:
        held = _MY_PREFERENCE.search(sentence)
        if not (held or mirrored) or _SHARED.search(sentence) or not uses_memory(sentence, keys):
            return sentence
        sentence = _MY_PREFERENCE.sub(lambda m: "Your" if m.group(1) == "My" else "your", sentence)
        return _I_PREFER.sub(lambda m: "you" if sentence[:m.start()].strip() else "You", sentence)

    return re.sub(r"[^.!?]+[.!?]*", lambda m: turn(m.group(0)), speech)


def repaired(speech: str, stated: Sequence[str], keys: frozenset[str] = frozenset(), asked: str = "") -> str:
    """``speech`` with the memory's spelling of its words (:func:`respell`) and the user's remembered
    preferences told as the user's (:func:`as_said_to_user`); unchanged without ``stated``."""
    if not stated:
        return speech
    return as_said_to_user(respell(speech, stated), keys, asked)


def respelt(action: Action, stated: Sequence[str], keys: frozenset[str] = frozenset(),
            asked: str = "") -> Action:
    if action.name != "speak" or not stated:
        return action
    return Action("speak", {**action.params,
                            "text": repaired(str(action.params["text"]), stated, keys, asked)})


def uses_memory(speech: str, keys: frozenset[str]) -> bool:
    """True when ``speech`` says one of the memory words ``keys`` (stems, as :func:`memory_words`); a
    word that begins with a key of five letters or more counts too ("painter" for "painting"; a
    misspelt memory word is respelt before the check, :func:`respell`)."""
    long = [k for k in keys if len(k) >= 5]
    return any((w := _key(t)) in keys or any(w.startswith(k) for k in long) for t in tokenize(speech))


_US = re.compile(r"\b(?:we|us|our|ours|let's)\b", re.I)
# what an answer about the user opens with, so that the model goes on speaking to the user
ANSWER_LEAD = "You"


def answer_lead(words: str) -> str:
    """How an answer to ``words`` from memory begins: "You" when the user asks about themself alone.

    Asked "Which language am I learning?", a small model mirrors the question's "I" ("I'm learning
    Korean."); begun with "You", the same model says the user's fact to the user. A question about
    "we" or "us" is left to the model.
    """
    return ANSWER_LEAD if FIRST_PERSON.search(words) and not _US.search(words) else ""


# the longest recalled statement an answer begins with: a longer one is told in the model's own words
FACT_LEAD_MAX_WORDS = 16
# the first person left in a statement (the user's "our rabbit"), which the robot would say as its own
_OWN_WORDS = re.compile(r"\b(?:I|I'm|I've|I'd|I'll|me|my|mine|myself|we|we're|us|our|ours)\b", re.I)
_TOLD = re.compile(r"^you told me:\s*", re.I)


def fact_lead(focus: Sequence[str], user: str, words: str, names: Sequence[str] = ()) -> str:
    """The recalled statement an answer about the user alone begins with, said to the user, or "".

    ``focus`` holds the statements nearest the question, nearest first (:func:`memory_focus`). The lead
    is one that says everything the others say (a fact and the episode it came from), a stored fact
    before the user's own words, so an ambiguous recall is left to the model. Asked "What's my sibling
    called?", "Your sister's name is Klara." rather than the model's "You're my sibling, Kofi." ``names``
    (the user's and the robots') must not be in it, nor the first person: a statement the second person
    cannot be made of is skipped.
    """
    if not focus or not answer_lead(words):
        return ""
    keys = [memory_words([s], words, names) for s in focus]
    covering = [i for i, k in enumerate(keys) if k and all(other <= k for other in keys)]
    for i in sorted(covering, key=lambda i: _TOLD_BY.match(focus[i]) is not None):
        if said := _said_to(focus[i], user, names):
            return said
    return ""


def answer_opening(focus: Sequence[str], user: str, words: str, names: Sequence[str],
                   said: Sequence[str] = ()) -> str:
    """How an answer from memory to ``words`` begins: the fact (:func:`fact_lead`) and a space, else "You"
    (:func:`answer_lead`), else "". A fact in one of the lines ``said`` this turn (the other robot's) is
    not said again: the same words twice are a copy."""
    fact = fact_lead(focus, user, words, names)
    if fact and not any(fact.casefold() in line.casefold() for line in said):
        return fact + " "
    return answer_lead(words)


# a sentence that only greets or says who is speaking: "Hi, this is you.", "Hello!"
_GREETING = re.compile(
    r"^\W*(?:(?:hi|hello|hey|good (?:morning|afternoon|evening))\b[^.!?]*|this is you)[.!?]*$", re.I)
_TOLD_BY = re.compile(r'^[^"]+ said: "')


def _said_to(statement: str, user: str, names: Sequence[str]) -> str:
    """``statement`` as one sentence to the user, or "" when it cannot be said so (see fact_lead)."""
    said = fact_to_user(statement, user)
    told = _TOLD.match(said)
    inner = said[told.end():] if told else said
    if told:  # the user's greeting ("Hi, this is Lena.") is no part of the fact
        inner = " ".join(s for s in split_sentences(inner) if not _GREETING.match(s))
    named = {n.casefold() for n in (user, *names) if n}
    if (len(inner.split()) > FACT_LEAD_MAX_WORDS or _OWN_WORDS.search(inner)
            or len(split_sentences(inner)) != 1
            or named & {w.casefold() for w in re.findall(r"[A-Za-z]+", inner)}):
        return ""
    said = f"You told me {inner}" if told else inner
    return said[:1].upper() + said[1:]
