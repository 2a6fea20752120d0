"""Requests for library actions in the user's words, turned into actions before the model plans.

"Nova, can you wave?" is answered by a wave whatever the model writes: the planner places the
requested actions first in the policy and the model adds only the words. A request is an action
phrase in request form: an imperative at the start of the sentence (after the robot's name or
"please"), or after a request frame ("can you", "show me", "I'd love to see you"), with at most a
few filler words between. Further phrases joined to a request by "and" or "then" are requests too.
Conditional ("nod if you agree") and negated ("don't sit") sentences request nothing.

Each sentence goes to the robots it names (the vocative, or a robot named as the one to act); a
sentence that names none goes to the robots of the sentence before it, and at the start of the
utterance to whoever the coordinator selected.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

from m2hri_edge.coordination.addressing import find_addressing, name_similarity, normalize
from m2hri_edge.planning.actions import ActionLibrary
from m2hri_edge.types import Action

STEP_M = 0.1  # how far one NAO step goes, roughly
WALK_M = 0.3  # "walk forward" with no distance
LOOK_YAW = 0.7  # rad: "look left"
LOOK_PITCH = 0.35  # rad: "look down" (pitch down is positive)
LOOK_S = 1.2  # seconds a requested head movement takes

_Build = Callable[[re.Match[str]], Action | None]


@dataclass(frozen=True)
class ActionRequest:
    """One requested action: what to do, the words that asked for it, and for whom.

    ``agents`` is () when the sentence named nobody: the request is for whoever answers the turn.
    """

    action: Action
    phrase: str
    agents: tuple[str, ...]


_NUMBERS = {"a": 1.0, "an": 1.0, "one": 1.0, "two": 2.0, "three": 3.0, "four": 4.0, "five": 5.0,
            "half a": 0.5, "a couple of": 2.0, "a few": 3.0}
_AMOUNT = (r"(?:(?P<n>\d+(?:\.\d+)?|half a|a couple of|a few|one|two|three|four|five|an?)\s+"
           r"(?P<unit>steps?|met(?:er|re)s?|m|centimet(?:er|re)s?|cm)\s+)?")


def _distance(m: re.Match[str]) -> float:
    n, unit = m.groupdict().get("n"), m.groupdict().get("unit") or ""
    if not n:
        return WALK_M
    value = float(n) if n[0].isdigit() else _NUMBERS[n]
    if unit.startswith("step"):
        return value * STEP_M
    if unit.startswith("c"):
        return value / 100.0
    return value


def _walk(m: re.Match[str]) -> Action:
    way = m.group("way") or ""
    d = _distance(m)
    if way.startswith("back"):
        return Action("walk_to", {"x_m": -d, "y_m": 0.0, "theta_rad": 0.0})
    if way.endswith("left"):
        return Action("walk_to", {"x_m": 0.0, "y_m": d, "theta_rad": 0.0})
    if way.endswith("right"):
        return Action("walk_to", {"x_m": 0.0, "y_m": -d, "theta_rad": 0.0})
    return Action("walk_to", {"x_m": d, "y_m": 0.0, "theta_rad": 0.0})


def _turn(m: re.Match[str]) -> Action:
    way = m.group("way") or ""
    if "round" in way or not way:
        angle = math.pi
    else:
        degrees = m.group("deg")
        angle = math.radians(float(degrees)) if degrees else math.pi / 2
        angle = -angle if "right" in way else angle
    return Action("turn", {"angle_rad": angle})


def _look(m: re.Match[str]) -> Action:
    way = m.group("way")
    yaw = LOOK_YAW if way.endswith("left") else -LOOK_YAW if way.endswith("right") else 0.0
    pitch = -LOOK_PITCH if way == "up" else LOOK_PITCH if way == "down" else 0.0
    return Action("head", {"yaw_rad": yaw, "pitch_rad": pitch, "duration_s": LOOK_S})


def _gesture(name: str) -> _Build:
    return lambda m: Action("gesture", {"name": name})


def _posture(name: str) -> _Build:
    return lambda m: Action("posture", {"name": name})


def _point(m: re.Match[str]) -> Action:
    way = m.group("way") or ""
    return Action("gesture", {"name": "point_left" if "left" in way else "point_right" if "right" in way
                              else "point_forward"})


_SIDE = r"(?:to (?:the |your )?|towards? (?:the |your )?|the |your )?"
# (pattern, builder): the pattern is the action phrase itself, matched in lower case
PHRASES: tuple[tuple[str, _Build], ...] = (
    (r"\bshak(?:e|ing) (?:your |the |ur |her |his |its )?head\b|\bhead ?shake\b"
     r"|\bshake of (?:the|your) head\b", _gesture("shake_head")),
    (r"\b(?:wave|call|bring) (?:me|us) over\b|\bbeckon(?:ing)?\b", _gesture("beckon")),
    (r"\bwav(?:e|ing)\b", _gesture("wave")),
    (r"\bbow(?:ing)?\b(?! tie)", _gesture("bow")),
    (r"\bnod(?:ding)?\b", _gesture("nod")),
    (r"\bpoint(?:ing)?\b(?! out| of)(?: (?:straight )?(?P<way>" + _SIDE
     + r"(?:left|right)|ahead|forward|at me|at us))?", _point),
    (r"\bshrug(?:ging)?\b", _gesture("shrug")),
    (r"\bopen (?:up )?(?:your |both )?arms\b|\barms (?:wide )?open\b|\b(?:a |big )*hug\b",
     _gesture("open_arms")),
    (r"\b(?:a )?think(?:ing|er'?s)? (?:pose|face)\b|\blook (?:thoughtful|pensive)\b", _gesture("think")),
    (r"\b(?:put |place )?(?:your |both )?hands? on (?:your )?hips\b", _gesture("hands_on_hips")),
    (r"\bcelebrat(?:e|ing|ion)\b|\bvictory dance\b|\bhappy dance\b", _gesture("celebrate")),
    (r"\bcheer(?:ing)?\b(?! (?:me |us |him |her |them )?up)", _gesture("cheer")),
    (r"\blook(?:ing)? (?:a)?round\b|\blook about\b", _gesture("look_around")),
    (r"\b(?:look|turn your head|glance)(?:ing)? (?P<way>" + _SIDE
     + r"(?:left|right)|up|down|at me|at us|straight ahead|ahead|forward)\b", _look),
    (r"\bsit(?:ting)?(?: (?:down|back))?\b|\b(?:take|have) a seat\b", _posture("Sit")),
    (r"\bstand(?:ing)?(?: (?:up|back up|tall))?\b|\bget (?:back )?up\b", _posture("StandInit")),
    (r"\bcrouch(?:ing)?(?: down)?\b|\bsquat(?:ting)?\b", _posture("Crouch")),
    (r"\b(?:turn|spin)(?:ing)? (?:(?P<deg>\d+) degrees )?(?P<way>(?:a)?round|" + _SIDE
     + r"(?:left|right))\b|\bspin\b", _turn),
    (r"\b(?:walk|step|move|come)(?:ing)? " + _AMOUNT + r"(?P<way>forwards?|ahead|backwards?|back|closer|here"
     r"|over here|to me|towards me|(?:to (?:the |your )?)?(?:left|right))\b", _walk),
    (r"\btake (?P<n>a|one|two|three|four|five|\d+) (?P<unit>steps?)"
     r"(?: (?P<way>forwards?|ahead|backwards?|back))?\b", _walk),
    (r"\bwalk(?:ing)?\b(?: (?P<n>\d+(?:\.\d+)?|half a|a couple of|a few|one|two|three|four|five|an?) "
     r"(?P<unit>steps?|met(?:er|re)s?|m|centimet(?:er|re)s?|cm)\b)?(?P<way>)", _walk),
)
# what asks: right before the action phrase, with at most a few fillers between
_FRAME = re.compile(
    r"(?:\b(?:can|could|would|will) (?:you|ya|u)(?: please)?(?: mind)?|\bplease"
    r"|\b(?:show|give) (?:me|us)(?: how you)?"
    r"|\blet'?s(?: (?:see|have))?(?: you)?|\blet me see(?: you)?|\bcan (?:i|we) see(?: you)?"
    r"|\b(?:i'?d|i would|we'?d) (?:like|love) (?:(?:for )?you to(?: see(?: you)?)?|to see(?: you)?)"
    r"|\b(?:would|do) you (?:like|want) to|\b(?:i|we) (?:want|need) you to|\bgo ahead and|\btime (?:to|for)"
    r"|\bhow about|\bwhy don'?t you|\btry to|\bdo (?:a|an|your|the|us a|me a)|\bmind|\bcan you do)$"
)
_FILLERS = frozenset("a an the your us me for some little quick quickly big nice proper small just now "
                     "again also too both please go ahead and then do me us".split())
_CONNECTOR = re.compile(r"^(?:[\s,]|and|then|also|after that|next|please|a|an|the|your|little|quick|too)*$")
_OPENERS = frozenset("please now ok okay and then so well hey hi go ahead just quickly".split())
# the group as vocative: "Both of you, bow!" is an imperative
_GROUP = re.compile(r"\b(?:both of you|all of you|everyone|everybody|guys|robots)\b,?|\byou (?:both|two),")
_YOU_BOTH = re.compile(r"\byou (?:both|two)\b")
_CONDITIONAL = re.compile(r"\b(?:if|when|whenever|unless|once) (?:you|i|we|it|that)\b")
_NEGATED = re.compile(r"\b(?:don'?t|do not|never|stop|no need to|not|without|didn'?t|won'?t|can'?t)\b")
_WHY_NOT = re.compile(r"\bwhy don'?t you\b")
_SENTENCE = re.compile(r"[^.!?;]+[.!?;]*")
# a robot named before a modal is the one asked to act ("Can Orion bow?"), not a mention
_THIRD_PERSON = re.compile(r"\b(?:can|could|would|will|should|let|have|make)\s+$")


def _requested_at(sentence: str, start: int) -> bool:
    """True when the action phrase starting at ``start`` is asked for: imperative or after a frame."""
    before = sentence[:start].strip(" ,")
    words = re.findall(r"[a-z']+", before)
    while words and words[-1] in _FILLERS:
        if _FRAME.search(" ".join(words)):
            return True
        words.pop()
    text = " ".join(words)
    if _FRAME.search(text):
        return True
    return all(w in _OPENERS for w in words)


def _spans(sentence: str, library: ActionLibrary) -> list[tuple[int, int, Action]]:
    """Every library action phrase in ``sentence`` (lower case), earliest first, overlaps dropped."""
    found: list[tuple[int, int, Action]] = []
    for pattern, build in PHRASES:
        for m in re.finditer(pattern, sentence):
            if any(s < m.end() and m.start() < e for s, e, _ in found):
                continue
            action = build(m)
            if action is None:
                continue
            action = _clip(action, library)
            if not library.validate([action]):  # a gesture or posture this library lacks is not asked for
                found.append((m.start(), m.end(), action))
    return sorted(found, key=lambda f: f[0])


def _clip(action: Action, library: ActionLibrary) -> Action:
    """``action`` with its numbers moved into the library's bounds ("walk 9 meters" walks as far as
    allowed)."""
    bounds = library.bounds.get(action.name)
    if not bounds:
        return action
    params = {k: min(max(float(v), bounds[k][0]), bounds[k][1]) if k in bounds else v
              for k, v in action.params.items()}
    return Action(action.name, params)


def sentence_requests(sentence: str, library: ActionLibrary,
                      names: Sequence[str] = ()) -> list[tuple[Action, str]]:
    """The actions one sentence requests, in the order asked, with the words that asked for each."""
    lowered = normalize(sentence).replace("\u2019", "'")
    for name in names:
        # the vocative is not part of the request ("Nova, wave" is an imperative); an actor is "you"
        lowered = re.sub(rf"\b{re.escape(name.lower())}\b,?",
                         lambda m: " you " if _THIRD_PERSON.search(m.string[:m.start()]) else " ", lowered)
    lowered = _YOU_BOTH.sub("you", _GROUP.sub(" ", lowered))
    if _CONDITIONAL.search(lowered):
        return []
    out: list[tuple[Action, str]] = []
    last_end = -1
    for start, end, action in _spans(lowered, library):
        chained = last_end >= 0 and _CONNECTOR.match(lowered[last_end:start]) is not None
        if not (chained or _requested_at(lowered, start)):
            continue
        if _NEGATED.search(_WHY_NOT.sub(" ", lowered[:start])) and not chained:
            continue
        out.append((action, lowered[start:end].strip()))
        last_end = end
    return out


def find_requests(text: str, library: ActionLibrary, names: Mapping[str, Sequence[str]],
                  threshold: float = 0.78) -> list[ActionRequest]:
    """Every requested library action in ``text``, each with the robots it is for.

    ``names``: robot name -> every name it answers to (as the coordinator matches them).
    """
    out: list[ActionRequest] = []
    agents: tuple[str, ...] = ()
    for m in _SENTENCE.finditer(text):
        sentence = m.group()
        addressing = find_addressing(sentence, names, threshold)
        heard = _heard_names(sentence, addressing.named, names, threshold)
        if addressing.everyone:
            agents = tuple(names)
        elif addressing.vocative:
            agents = addressing.vocative
        elif actors := _actors(sentence, heard):
            agents = actors
        words = [w for ws in heard.values() for w in ws]
        out.extend(ActionRequest(action, phrase, agents)
                   for action, phrase in sentence_requests(sentence, library, words))
    return out


def _heard_names(sentence: str, named: Mapping[str, float], names: Mapping[str, Sequence[str]],
                 threshold: float) -> dict[str, list[str]]:
    """Per robot named, the words of ``sentence`` heard as its name (exact or as ASR spelt them)."""
    words = re.findall(r"[A-Za-z']+", sentence)
    return {agent: [w for alias in names.get(agent, (agent,)) for w in words
                    if name_similarity(w.lower(), alias.lower()) >= threshold] for agent in named}


def _actors(sentence: str, heard: Mapping[str, Sequence[str]]) -> tuple[str, ...]:
    """Robots named as the ones to act ("Can Orion bow?"), not merely mentioned ("wave to Orion")."""
    lowered = normalize(sentence)
    out = []
    for agent, words in heard.items():
        for word in words:
            at = lowered.find(word.lower())
            if at >= 0 and _THIRD_PERSON.search(lowered[:at]):
                out.append(agent)
                break
    return tuple(out)


def requests_for(agent: str, requests: Sequence[ActionRequest],
                 selected: Sequence[str]) -> tuple[Action, ...]:
    """The actions ``agent`` was asked for: those for it by name, and unnamed ones when it was selected."""
    out: list[Action] = []
    for r in requests:
        if (agent in r.agents or (not r.agents and agent in selected)) and r.action not in out:
            out.append(r.action)
    return tuple(out)


def describe(action: Action) -> str:
    """The action in a few words, as the prompt tells the model what it is doing."""
    p = action.params
    if action.name == "gesture":
        return {"shake_head": "shaking your head", "look_around": "looking around",
                "open_arms": "opening your arms", "hands_on_hips": "putting your hands on your hips",
                "point_left": "pointing to your left",
                "point_right": "pointing to your right", "point_forward": "pointing ahead",
                "think": "striking a thinking pose"}.get(str(p["name"]), _ing(str(p["name"])))
    if action.name == "posture":
        return {"Sit": "sitting down", "SitRelax": "sitting down", "Crouch": "crouching"}.get(str(p["name"]),
                                                                                                "standing up")
    if action.name == "head":
        yaw, pitch = float(p["yaw_rad"]), float(p["pitch_rad"])
        where = "left" if yaw > 0.1 else "right" if yaw < -0.1 else "up" if pitch < -0.1 else \
            "down" if pitch > 0.1 else "at the user"
        return f"looking {where}"
    if action.name == "turn":
        a = float(p["angle_rad"])
        return "turning around" if abs(a) > 2.5 else f"turning {'left' if a > 0 else 'right'}"
    if action.name == "walk_to":
        x, y = float(p["x_m"]), float(p["y_m"])
        way = "forward" if x > 0 else "back" if x < 0 else "to your left" if y > 0 else "to your right"
        return f"walking {way}"
    return action.name


def told_doing(requested: Sequence[Action], refused: Sequence[Action], user: str) -> list[str]:
    """What the model is told it is doing at the user's request, and what it cannot do now."""
    lines = []
    if requested:
        doing = ", then ".join(describe(a) for a in requested)
        lines.append(f"{user} asked you to do it and you are {doing} now. Say one short sentence about it, "
                     f"as the one {doing}, in your own words.")
    if refused:
        lines.append(f"You cannot do this right now: {', '.join(describe(a) for a in refused)}. "
                     "Say so briefly.")
    return lines


def _ing(verb: str) -> str:
    if verb.endswith("e") and not verb.endswith("ee"):
        return verb[:-1] + "ing"
    if re.fullmatch(r"[^aeiou]*[aeiou][bdgmnpt]", verb):
        return verb + verb[-1] + "ing"
    return verb + "ing"


_FIRST = re.compile(r"send posture (\w+) first")
# try_add(placed, action) -> None when the twin accepts ``action`` after ``placed``, else why not
TryAdd = Callable[[Sequence[Action], Action], "str | None"]


def place(requested: Sequence[Action],
          try_add: TryAdd) -> tuple[tuple[Action, ...], tuple[Action, ...], list[str]]:
    """Places the requested actions in order: (placed, refused, notes).

    An action the twin refuses because the robot must stand first gets the posture the twin names
    before it ("stand up and walk" is what a person asked to walk while sitting does).
    """
    placed: list[Action] = []
    refused: list[Action] = []
    notes: list[str] = []
    for action in requested:
        why = try_add(placed, action)
        if why and (m := _FIRST.search(why)):
            posture = Action("posture", {"name": m.group(1)})
            if try_add(placed, posture) is None:
                placed.append(posture)
                why = try_add(placed, action)
        if why:
            refused.append(action)
            notes.append(f"requested {action.name} {dict(action.params)} not performed: {why}")
        else:
            placed.append(action)
    return tuple(placed), tuple(refused), notes


def _forms(action: Action) -> str:
    """The forms of the verb ``describe`` gives ``action``: "nod|nods|nodded|nodding" for a nod."""
    ing = describe(action).split()[0]
    if not ing.endswith("ing"):
        return re.escape(ing)
    base = ing[:-3]
    base = base[:-1] if len(base) > 2 and base[-1] == base[-2] else base
    stems = {base, base + "e"} if not base.endswith("e") else {base}
    return "|".join(sorted(rf"{re.escape(s)}(?:s|es|d|ed)?" for s in stems)) + rf"|{re.escape(ing)}"


def gives_user(speech: str, requested: Sequence[Action]) -> list[str]:
    """["user_part"] when ``speech`` makes the user the one doing an action asked of the robot:
    "I'd appreciate it if you could nod.", "Thank you for standing up!", "I can't wait to see you
    celebrate." A small model mirrors the request; the robot asked is the one doing it."""
    for action in requested:
        verb = _forms(action)
        subject = (r"(?<!\bfor )(?<!\bto )(?<!\bat )(?<!\bshow )(?<!\bgive )\byou(?:'re|'ll)?"
                   r"(?: (?:are|will|can|could|would|should|might|to|want to|really|just|also|now))*")
        if re.search(rf"{subject} (?:{verb})\b|\bthanks?(?: you)? (?:so much )?for (?:{verb})\b", speech,
                     re.I):
            return ["user_part"]
    return []

