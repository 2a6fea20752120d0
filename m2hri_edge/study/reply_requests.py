"""Request checks of what a listener hears: did the robot asked for an action perform it, and speak as the
one performing it (see :mod:`m2hri_edge.study.reply_checks` for the other checks and their definitions).

- ``request_compliance``: the user asks a named robot (also misspelt, as ASR writes it) for an action of its
  library -> that robot performs one in the same turn.
- ``user_part``: on a turn that asks a robot for an action, a robot's line gives that action to the user:
  "I'd appreciate it if you could nod.", "Thank you for standing up, Greta!", "I can't wait to see you
  celebrate." (asked "let me see you celebrate"). The robot asked is the one doing it.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from difflib import SequenceMatcher

from m2hri_edge.study.dialogue import CheckResult, Dialogue, Finding, RobotLine


# ---------------------------------------------------------------- names
def _name_pattern(name: str) -> re.Pattern[str]:
    return re.compile(rf"\b{re.escape(name)}\b", re.IGNORECASE)


def _sounds_like(token: str, name: str) -> bool:
    """An ASR spelling of ``name``: same first two letters, close in spelling ("Nover", "Orian", "Novah")."""
    token, name = token.lower(), name.lower()
    if token == name:
        return True
    if len(token) < 3 or token[:2] != name[:2] or abs(len(token) - len(name)) > 2 or token in _NOT_NAMES:
        return False
    return SequenceMatcher(None, token, name).ratio() >= 0.66


_MENTIONED = re.compile(r"\b(?:to|at|with|about|for|from|than|like|as|of)\s+$", re.IGNORECASE)
_NOT_NAMES = frozenset(
    {
        "novel",
        "november",
        "now",
        "nose",
        "none",
        "note",
        "notice",
        "over",
        "order",
        "orange",
        "origin",
        "original",
        "ornament",
    }
)


def named_robots(text: str, agents: Iterable[str]) -> list[str]:
    """Robots the user addresses by name: the exact name
    anywhere, an ASR spelling at the start or before a comma."""
    found = []
    tokens = list(re.finditer(r"[A-Za-z]+", text))
    for agent in agents:
        # "wave goodbye to Orion" speaks of Orion; it does not ask Orion
        if any(not _MENTIONED.search(text[:m.start()]) for m in _name_pattern(agent).finditer(text)):
            found.append(agent)
            continue
        for i, tok in enumerate(tokens):
            after, before = text[tok.end():tok.end() + 1], text[:tok.start()].rstrip()
            vocative = i == 0 or after == "," or (before.endswith(",") and after in {"?", "!", ".", ""})
            if vocative and tok.group()[0].isupper() and _sounds_like(tok.group(), agent):
                found.append(agent)
                break
    return found


# ---------------------------------------------------------------- request compliance
# action phrase -> what performs it: ("gesture"|"posture", names) or (action kind, ())
_ACTION_PHRASES: tuple[tuple[str, str, tuple[str, ...]], ...] = (
    (r"\bwav(?:e|ing)\b(?! at a)", "gesture", ("wave",)),
    (r"\bbow(?:ing)?\b", "gesture", ("bow",)),
    (r"\bnod(?:ding)?\b", "gesture", ("nod",)),
    (r"\bshak(?:e|ing) (?:your|the|ur) head\b|\bhead ?shake\b", "gesture", ("shake_head",)),
    (r"\bpoint\w* (?:to |at |towards? )?(?:your |the |ur )?left\b", "gesture", ("point_left",)),
    (r"\bpoint\w* (?:to |at |towards? )?(?:your |the |ur )?right\b", "gesture", ("point_right",)),
    (r"\bpoint\w* (?:straight |right )?(?:ahead|forward|at me|to me|at us)\b", "gesture", ("point_forward",)),
    (r"\bshrug", "gesture", ("shrug",)),
    (r"\bopen (?:up )?(?:your |both )?arms\b|\barms (?:wide )?open\b|\bhug\b", "gesture", ("open_arms",)),
    (r"\bthink(?:ing)? (?:hard|pose|face)\b|\bhow you think\b|\blook thoughtful\b", "gesture", ("think",)),
    (r"\bcelebrat(?:e|ing|ion)\b", "gesture", ("celebrate", "cheer")),
    (r"\bbeckon|\b(?:wave|call) me over\b", "gesture", ("beckon",)),
    (r"\bhands? on (?:your )?hips\b", "gesture", ("hands_on_hips",)),
    (r"\bcheer\b", "gesture", ("cheer", "celebrate")),
    (r"\blook (?:a)?round\b", "gesture", ("look_around",)),
    (
        r"\blook (?:up|down|left|right|at me|over|to (?:your|"
        r"the) (?:left|right)|at the)\b|\bturn your head\b",
        "head",
        (),
    ),
    (r"\bsit(?:ting)?(?: down)?\b|\btake a seat\b", "posture", ("Sit", "SitRelax")),
    (r"\bstand(?:ing)? up\b|\bstand\b(?! for)|\bget up\b", "posture", ("Stand", "StandInit", "StandZero")),
    (r"\bcrouch|\bsquat", "posture", ("Crouch",)),
    (r"\bturn (?:a)?round\b|\bturn (?:to )?(?:your |the )?(?:left|right)\b|\bspin\b", "turn", ()),
    (r"\bwalk\b|\bsteps? (?:forward|back|closer|aside)\b|\bcome (?:closer|here|over)\b"
     r"|\bmove (?:forward|closer|back)\b", "walk_to", ()),
)
_CUE = re.compile(r"\b(?:can|could|would|will) you\b|\bplease\b|\b(?:show|give) (?:me|us)\b|\blet'?s see\b|"
                  r"\bi'?d (?:like|love) (?:you|to see)\b|\blet me see\b|\bwhy don'?t you\b|\bwant you to\b"
                  r"|\bdo a\b|\bgo ahead\b|\bfor me\b")
_IMPERATIVE = re.compile(r"^(?:please |now |ok |okay |and )*"
                         r"(?:wave|bow|nod|shake|point|shrug|open|celebrate|beckon|"
                         r"put|cheer|look|sit|stand|get|crouch|squat|turn|spin|walk|step|come|move|show|give|do|"
                         r"raise|take)\b")
_CONDITIONAL = re.compile(r"\bif you\b|\bwhen you\b")
_NEGATED = re.compile(r"(?<!why )\b(?:don'?t|do not|never|stop|no need to)\b")


def requested_actions(text: str) -> list[tuple[str, tuple[str, ...], str]]:
    """The library actions ``text`` requests: (kind, accepted names, the phrase), one per phrase found."""
    out: list[tuple[str, tuple[str, ...], str]] = []
    for sentence in re.split(r"(?<=[.!?])\s+", text):
        lowered = sentence.lower()
        bare = re.sub(r"^[\w']+,\s*", "", lowered).strip()
        if _CONDITIONAL.search(lowered) or _NEGATED.search(lowered):
            continue
        if not (_CUE.search(lowered) or _IMPERATIVE.match(bare)):
            continue
        for pattern, kind, names in _ACTION_PHRASES:
            match = re.search(pattern, lowered)
            if match and not any(match.group() in p for _, _, p in out):
                out.append((kind, names, match.group()))
    return out


def _performs(line: RobotLine | None, kind: str, names: tuple[str, ...]) -> bool:
    if line is None:
        return False
    for motion in line.motions:
        name = (motion.get("params") or {}).get("name")
        if motion.get("name") == kind and (not names or name in names):
            return True
        if kind == "head" and motion.get("name") == "gesture" and name == "look_around":
            return True
        if names == ("look_around",) and motion.get("name") == "head":
            return True
    return False


def check_requests(dialogue: Dialogue) -> CheckResult:
    findings, checked = [], 0
    for turn in dialogue.turns:
        asked = requested_actions(turn.text)
        if not asked:
            continue
        for agent in named_robots(turn.text, dialogue.agents):
            line = next((ln for ln in turn.lines if ln.agent == agent), None)
            for kind, names, phrase in asked:
                checked += 1
                if not _performs(line, kind, names):
                    shown = line or RobotLine(turn.file, turn.session, turn.turn, agent, "")
                    did = ", ".join(
                        str((m.get("params") or {}).get("name", m.get("name"))) for m in shown.motions
                    )
                    findings.append(Finding("request_compliance", shown,
                                            f"asked to {phrase!r}; performed {did or 'no motion'}"))
    return CheckResult("request_compliance", checked, tuple(findings))


# ---------------------------------------------------------------- the user's part
# words that may stand between "you" and the action it is given: "you could nod", "you're nodding"
_YOU_DOING = frozenset("""'re are 'll will can could would should might to want wanna gonna going really
    just also now all both two please""".split())
_THANKS_FOR = re.compile(r"\b(?:thank you|thanks) (?:so much |again )?for ([a-z]+)")
# "you" as an object ("I'll show you a wave", "bow to you"): the robot is still the one doing it
_YOU_OBJECT = re.compile(r"\b(?:show|give|tell|for|to|at|with|towards?|wave|nod|bow)\s+$")


def _action_key(word: str) -> str:
    """One key for an action word's forms: wave, waves, waving and waved; celebrate and celebration."""
    word = word.lower()
    for suffix in ("ation", "ing", "ed", "es", "s", "e"):
        if word.endswith(suffix) and len(word) - len(suffix) >= 3:
            word = word[: -len(suffix)]
            break
    return word[:-1] if len(word) > 3 and word[-1] == word[-2] else word


def _requested_keys(text: str) -> set[str]:
    return {_action_key(phrase.split()[0]) for _, _, phrase in requested_actions(text)}


def gives_user_the_action(speech: str, keys: set[str], user_names: Iterable[str] = ()) -> str:
    """The words of ``speech`` that make the user the one doing a requested action (``keys``), or ""."""
    text = speech.lower().replace("\u2019", "'")
    tokens = list(re.finditer(r"[a-z]+(?:'[a-z]+)?", text))
    users = {n.lower() for n in user_names if n}
    for i, tok in enumerate(tokens):
        if _action_key(tok.group()) not in keys:
            continue
        j = i - 1
        while j >= 0 and tokens[j].group() in _YOU_DOING:
            j -= 1
        if j >= 0 and i - j <= 3:
            subject = tokens[j].group()
            before = text[:tokens[j].start()]
            if subject in ("you", "you're", "you'll") and not _YOU_OBJECT.search(before):
                return text[tokens[j].start():tok.end()]
            if subject in users and j == i - 1:
                return text[tokens[j].start():tok.end()]
    thanks = _THANKS_FOR.search(text)
    if thanks and _action_key(thanks[1]) in keys:
        return thanks.group()
    return ""


def check_user_part(dialogue: Dialogue) -> CheckResult:
    """``user_part``: on each turn that asks for an action, every robot line that gives it to the user."""
    findings, checked = [], 0
    for turn in dialogue.turns:
        keys = _requested_keys(turn.text)
        if not keys:
            continue
        for line in turn.lines:
            if not line.speech:
                continue
            checked += 1
            if words := gives_user_the_action(line.speech, keys, [turn.user_id]):
                findings.append(Finding("user_part", line, f"gives the user the requested action: {words!r}"))
    return CheckResult("user_part", checked, tuple(findings))
