"""The study's outcome measures, computed from the run folders that :mod:`m2hri_edge.study.runner` writes.

Everything here reads transcripts and the expectations stored in ``run.json``; nothing reads a config.
The judges see only what each robot said, as speaker "a" (the first robot) and "b" (the second),
never which robot was configured high.
"""

from __future__ import annotations

import json
import re
from collections import defaultdict
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from m2hri_edge.study import stats
from m2hri_edge.study.dialogue import RobotLine
from m2hri_edge.study.judge_base import NoLinesError, TraitJudge
from m2hri_edge.study.judges import PREREGISTERED, make_judge, recognise
from m2hri_edge.study.reply_checks import facts_in, names_in, said_to_user

TRAIT_LETTER = {"openness": "O", "conscientiousness": "C", "extraversion": "E", "agreeableness": "A",
                "neuroticism": "N"}
# the share of participants who recognised the high-trait robot in the paper's study
PAPER_RECOGNITION = {
    "openness": 0.933,
    "conscientiousness": 0.667,
    "extraversion": 0.933,
    "agreeableness": 0.867,
    "neuroticism": 0.867,
}
# a robot line this similar (token Jaccard) to an earlier robot line of the session counts as repeated content
REPEAT_JACCARD = 0.8


# -- transcripts --------------------------------------------------------------------------------------------

@dataclass(frozen=True)
class TurnRecord:
    """One user turn of a transcript: the user's words, who was selected, what each robot did and said."""

    turn: int
    text: str
    selected: tuple[str, ...]
    acted: tuple[str, ...]  # robots that executed at least one action (a cue included), in order
    lines: Mapping[str, tuple[str, ...]]  # robot -> its spoken lines (cues left out)
    outcome: str = ""  # Decision.outcome (answer / silent / wait / unclear / to_group; "" when not logged)

    @property
    def answer(self) -> str:
        """Everything the robots said this turn, as one text."""
        return " ".join(line for lines in self.lines.values() for line in lines)


def read_transcript(path: Path) -> list[TurnRecord]:
    """The user turns of one session transcript, in order."""
    turns: dict[int, dict[str, Any]] = {}
    for n, raw in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
        try:
            rec = json.loads(raw)
        except json.JSONDecodeError:
            raise ValueError(f"{path}:{n}: not a JSON line") from None
        kind, t = rec.get("type"), rec.get("turn", 0)
        if kind == "user":
            turns[t] = {"text": rec.get("text", ""), "selected": (), "acted": [], "lines": defaultdict(list),
                        "outcome": ""}
        elif t in turns and kind == "decision":
            turns[t]["selected"] = tuple(rec["decision"].get("selected", ()))
            turns[t]["outcome"] = str(rec["decision"].get("outcome", ""))
        elif t in turns and kind == "execution":
            agent, result = rec["agent"], rec["result"]
            if agent not in turns[t]["acted"]:
                turns[t]["acted"].append(agent)
            action = result.get("action", {})
            # the quick acknowledgement cue ("Hmm.", "Ooh!") is a fixed line per extraversion level, not
            # something the model said; the paper's robots had none, so it is not judged as speech
            if (action.get("name") == "speak" and result.get("ok") and action.get("params", {}).get("text")
                    and not rec.get("cue")):
                turns[t]["lines"][agent].append(action["params"]["text"])
    return [
        TurnRecord(t, d["text"], d["selected"], tuple(d["acted"]),
                   {k: tuple(v) for k, v in d["lines"].items()}, d["outcome"])
        for t, d in sorted(turns.items())
    ]


def robot_lines(turns: Iterable[TurnRecord], agent: str) -> list[str]:
    """Everything ``agent`` said over ``turns``, in order."""
    return [line for t in turns for line in t.lines.get(agent, ())]


def run_sessions(run: Mapping[str, Any]) -> list[list[TurnRecord]]:
    """Each session of a run as its turns."""
    folder = Path(run["folder"])
    return [read_transcript(folder / s["transcript"]) for s in run["sessions"]]


def _script(run: Mapping[str, Any], session: int) -> list[dict[str, Any]]:
    return run["variation"]["sessions"][session]


# -- personality --------------------------------------------------------------------------------------------

@dataclass
class Recognition:
    """Recognition of the high robot on one trait over a set of runs."""

    trait: str
    n: int = 0
    correct: int = 0
    ties: int = 0
    no_lines: int = 0
    turn_agreement: list[float] = field(default_factory=list)
    robot_turns: int = 0  # (turn, robot) pairs over the runs
    speaking_turns: int = 0  # of those, the ones where the robot said something

    @property
    def speech_share(self) -> float:
        """How often a robot said anything when asked: without lines there is nothing to judge."""
        return self.speaking_turns / self.robot_turns if self.robot_turns else float("nan")

    @property
    def accuracy(self) -> float:
        return self.correct / self.n if self.n else float("nan")

    @property
    def ci(self) -> tuple[float, float]:
        return stats.wilson_interval(self.correct, self.n) if self.n else (float("nan"), float("nan"))

    @property
    def p_value(self) -> float:
        return stats.binomial_test(self.correct, self.n) if self.n else float("nan")

    @property
    def consistency(self) -> float:
        """Mean over runs of the share of turns whose verdict agrees with the whole conversation's."""
        return sum(self.turn_agreement) / len(self.turn_agreement) if self.turn_agreement else float("nan")


def preregistered_judges(chat: Any = None,
                         features: Mapping[str, tuple[str, str]] = PREREGISTERED) -> dict[str, TraitJudge]:
    """The judges the preregistered features (or ``features``) need, each built once."""
    return {name: make_judge(name, chat=chat) for name in {j for j, _ in features.values()}}


def personality_recognition(
    runs: Iterable[Mapping[str, Any]],
    judges: Mapping[str, TraitJudge],
    *,
    control: bool = False,
    features: Mapping[str, tuple[str, str]] = PREREGISTERED,
) -> dict[str, Recognition]:
    """Per trait: how often the preregistered feature (or the one in ``features``) picks the
    configured-high robot.

    A tie or a robot without any line counts as a miss (it is not a recognition). For the control block
    (``control=True``) every trait is judged against the nominal label, which should give about 50%.
    """
    out: dict[str, Recognition] = {}
    for run in runs:
        exp = run["variation"]["expected"]
        if bool(exp.get("control")) != control:
            continue
        a, b = run["agents"]
        truth = "a" if exp["high"] == a else "b"
        turns = run_sessions(run)[0]
        lines_a, lines_b = robot_lines(turns, a), robot_lines(turns, b)
        for trait in TRAIT_LETTER if control else [exp["trait"]]:
            rec = out.setdefault(trait, Recognition(trait))
            rec.n += 1
            rec.robot_turns += 2 * len(turns)
            rec.speaking_turns += sum(bool(t.lines.get(a)) + bool(t.lines.get(b)) for t in turns)
            letter = TRAIT_LETTER[trait]
            try:
                verdict = recognise(lines_a, lines_b, letter, judges, features)
            except NoLinesError:
                rec.no_lines += 1
                continue
            rec.ties += verdict == "tie"
            rec.correct += verdict == truth
            per_turn = [_turn_verdict(t, a, b, letter, judges, features) for t in turns]
            per_turn = [v for v in per_turn if v is not None]
            if per_turn:
                rec.turn_agreement.append(sum(v == verdict for v in per_turn) / len(per_turn))
    return out


@dataclass
class PairedRecognition:
    """Two conditions of the trait blocks on the same scripts: per (trait, variation), recognised or not."""

    first: str
    second: str
    only_first: int = 0
    only_second: int = 0
    both: int = 0
    neither: int = 0

    @property
    def pairs(self) -> int:
        return self.only_first + self.only_second + self.both + self.neither

    @property
    def p_value(self) -> float:
        """Exact McNemar test: the discordant pairs against an even split."""
        discordant = self.only_first + self.only_second
        return stats.binomial_test(self.only_first, discordant) if discordant else 1.0


def paired_recognition(
    runs: Iterable[Mapping[str, Any]],
    judges: Mapping[str, TraitJudge],
    first: str,
    second: str,
    features: Mapping[str, tuple[str, str]] = PREREGISTERED,
) -> PairedRecognition:
    """Compares conditions ``first`` and ``second`` run by run: the same block and variation under both."""
    seen: dict[str, dict[tuple[str, str], bool]] = {first: {}, second: {}}
    for run in runs:
        exp = run["variation"]["expected"]
        if exp.get("control") or run["condition"] not in seen:
            continue
        trait = exp["trait"]
        seen[run["condition"]][(trait, Path(run["folder"]).name)] = \
            personality_recognition([run], judges, features=features)[trait].correct == 1
    out = PairedRecognition(first, second)
    for key in sorted(set(seen[first]) & set(seen[second])):
        a, b = seen[first][key], seen[second][key]
        out.both += a and b
        out.neither += not (a or b)
        out.only_first += a and not b
        out.only_second += b and not a
    return out


def _turn_verdict(turn: TurnRecord, a: str, b: str, letter: str, judges: Mapping[str, TraitJudge],
                  features: Mapping[str, tuple[str, str]]) -> str | None:
    if not turn.lines.get(a) or not turn.lines.get(b):
        return None
    try:
        return recognise(list(turn.lines[a]), list(turn.lines[b]), letter, judges, features)
    except NoLinesError:
        return None


# -- memory -------------------------------------------------------------------------------------------------

_TOKEN = re.compile(r"[a-z0-9]+")


def _stem(word: str) -> str:
    """A light stemmer so that "dumpling" matches "dumplings" and "tacos" matches "taco"."""
    for suffix in ("ies", "es", "s"):
        if len(word) > len(suffix) + 2 and word.endswith(suffix):
            return word[: -len(suffix)] + ("y" if suffix == "ies" else "")
    return word


def tokens(text: str) -> list[str]:
    return [_stem(w) for w in _TOKEN.findall(text.casefold())]


def mentions(text: str, forms: Sequence[str]) -> bool:
    """True when ``text`` contains any of ``forms`` (synonyms) as a run of whole, lightly stemmed words."""
    words = tokens(text)
    for form in forms:
        want = tokens(form)
        if want and any(words[i:i + len(want)] == want for i in range(len(words) - len(want) + 1)):
            return True
    return False


@dataclass(frozen=True)
class MemoryScore:
    """One memory-block run: the share of preferences recalled, and of answers that used any preference."""

    variation: str
    condition: str
    recall: float
    awareness: float
    recalled: int
    asked: int
    spoken: int  # questions that got any spoken answer (recall cannot exceed spoken / asked)
    strict_recalled: int = (
        0  # ... by one robot line that also says it to the user, as the user's (the checker's)
    )

    @property
    def strict_recall(self) -> float:
        return self.strict_recalled / self.asked if self.asked else float("nan")


def memory_score(run: Mapping[str, Any]) -> MemoryScore:
    """Scores the second session: each question's answer should mention the preference it asks about.

    Strict recall also wants one robot's line to say it to the user and as the user's, not as the robot's own
    ("Yes, my pet is called Mochi") nor of the user in the third person ("Marta thinks ...").
    """
    script = _script(run, 1)
    sessions = run_sessions(run)
    turns = sessions[1]
    if len(turns) != len(script):
        raise ValueError(f"{run['folder']}: session 2 has {len(turns)} turns, the script {len(script)}")
    every = [form for p in run["variation"]["expected"]["preferences"] for form in p["forms"]]
    user_id = str(run["variation"].get("user_id") or "")
    stated = [(t.turn, t.text) for t in sessions[0]]
    names = names_in((text for _, text in stated), user_id)
    facts = facts_in(stated, user_id, names | set(run.get("agents") or ()))
    recalled = aware = spoken = strict = 0
    for scripted, turn in zip(script, turns, strict=True):
        recalled += mentions(turn.answer, scripted["recall"])
        aware += mentions(turn.answer, every)
        spoken += bool(turn.answer)
        strict += any(mentions(line, scripted["recall"])
                      and not said_to_user(RobotLine("", 1, turn.turn, agent, line), names, facts,
                                           [a for a in run.get("agents") or () if a != agent])
                      for agent, lines in turn.lines.items() for line in [" ".join(lines)])
    n = len(script)
    return MemoryScore(run["variation"]["id"], run["condition"], recalled / n, aware / n, recalled, n, spoken,
                       strict)


@dataclass(frozen=True)
class PairedComparison:
    """One measure with vs without a switch, paired by variation."""

    measure: str
    with_: list[float]
    without: list[float]

    @property
    def n(self) -> int:
        return len(self.with_)

    def mean(self, values: Sequence[float]) -> float:
        return sum(values) / len(values) if values else float("nan")

    @property
    def tests(self) -> dict[str, float]:
        """Paired t-test, Wilcoxon signed-rank and Cohen's d (NaN with fewer than 2 pairs)."""
        if self.n < 2:
            return {
                "t": float("nan"),
                "p_t": float("nan"),
                "w": float("nan"),
                "p_w": float("nan"),
                "d": float("nan"),
            }
        t, p_t = stats.paired_t(self.with_, self.without)
        w, p_w = stats.wilcoxon(self.with_, self.without)
        return {"t": t, "p_t": p_t, "w": w, "p_w": p_w, "d": stats.cohens_d_paired(self.with_, self.without)}


def pair(
    scores: Mapping[str, Mapping[str, float]], with_: str, without: str, measure: str
) -> PairedComparison:
    """Pairs per-variation values of two conditions (variations present in both, with a value in both)."""
    ids = sorted(
        i
        for i in set(scores.get(with_, {})) & set(scores.get(without, {}))
        if scores[with_][i] == scores[with_][i] and scores[without][i] == scores[without][i]
    )  # no NaN
    return PairedComparison(measure, [scores[with_][i] for i in ids], [scores[without][i] for i in ids])


def memory_comparison(runs: Iterable[Mapping[str, Any]]) -> tuple[list[MemoryScore], list[PairedComparison]]:
    """Memory-block scores per run, and recall and awareness paired memory_on vs memory_off."""
    scores = [memory_score(r) for r in runs if r["kind"] == "memory"]
    measures = ("recall", "strict_recall", "awareness")
    by: dict[str, dict[str, dict[str, float]]] = {m: defaultdict(dict) for m in measures}
    for s in scores:
        for m in measures:
            by[m][s.condition][s.variation] = getattr(s, m)
    return scores, [pair(by[m], "memory_on", "memory_off", m) for m in measures]


# -- coordination -------------------------------------------------------------------------------------------

@dataclass
class CoordinationCounts:
    """Who answered, over a set of coordination-block turns, for one policy (the system or a baseline)."""

    # floats: the random baseline adds expected (fractional) counts
    named: float = 0
    overlap: float = 0  # a named turn answered by more than one robot
    appropriate: float = 0  # a named turn the addressed robot answered
    right_only: float = 0  # a named turn answered by the addressed robot alone
    implicit: float = 0
    implicit_multiple: float = 0
    turns: float = 0
    no_reply: float = 0
    no_speech: float = (
        0  # turns where no robot said anything (a nod or cue only, or nothing): the system's only
    )
    lines: float = 0
    repeated: float = 0
    # the coordinator's outcome of each turn (coordinator.outcomes), the system's only
    outcome_answer: float = 0
    outcome_silent: float = 0
    outcome_wait: float = 0
    outcome_unclear: float = 0
    outcome_to_group: float = 0
    outcome_implicit_wait: float = 0  # of the implicit turns: the outcomes that exist for them
    outcome_implicit_unclear: float = 0

    def add_outcome(self, outcome: str, implicit: bool) -> None:
        if outcome in OUTCOMES:
            setattr(self, f"outcome_{outcome}", getattr(self, f"outcome_{outcome}") + 1)
            if implicit and outcome in ("wait", "unclear"):
                setattr(self, f"outcome_implicit_{outcome}", getattr(self, f"outcome_implicit_{outcome}") + 1)

    def add(self, addressed: Sequence[str] | None, answered: set[str]) -> None:
        self.turns += 1
        self.no_reply += not answered
        if addressed:
            self.named += 1
            self.overlap += len(answered) > 1
            self.appropriate += addressed[0] in answered
            self.right_only += answered == set(addressed)
        else:
            self.implicit += 1
            self.implicit_multiple += len(answered) > 1

    def rates(self) -> dict[str, float]:
        def rate(k: float, n: float) -> float:
            return k / n if n else float("nan")

        return {"overlap": rate(self.overlap, self.named), "appropriate": rate(self.appropriate, self.named),
                "right_only": rate(self.right_only, self.named),
                "implicit_multiple": rate(self.implicit_multiple, self.implicit),
                "no_reply": rate(self.no_reply, self.turns), "no_speech": rate(self.no_speech, self.turns),
                "repeated": rate(self.repeated, self.lines),
                **{f"outcome_{k}": rate(getattr(self, f"outcome_{k}"), self.turns) for k in OUTCOMES},
                **{f"outcome_implicit_{k}": rate(getattr(self, f"outcome_implicit_{k}"), self.implicit)
                   for k in ("wait", "unclear")}}


BASELINES = ("both_answer", "random_robot", "most_recent")
OUTCOMES = ("answer", "silent", "wait", "unclear", "to_group")


def coordination_counts(run: Mapping[str, Any]) -> dict[str, CoordinationCounts]:
    """The run's own counts ("system") and the baselines' on the same turns.

    Baselines: both robots always answer; a random robot (its expected counts, halves included); the
    robot that spoke last in this conversation (the first robot before anyone has spoken).
    """
    agents = list(run["agents"])
    script = _script(run, 0)
    turns = run_sessions(run)[0]
    if len(turns) != len(script):
        raise ValueError(f"{run['folder']}: the transcript has {len(turns)} turns, the script {len(script)}")
    out = {k: CoordinationCounts() for k in ("system", *BASELINES)}
    last: str | None = None
    said: list[set[str]] = []
    for scripted, turn in zip(script, turns, strict=True):
        addressed = scripted["addressed"]
        out["system"].add(addressed, set(turn.acted))
        out["system"].add_outcome(turn.outcome, implicit=not addressed)
        out["both_answer"].add(addressed, set(agents))
        out["most_recent"].add(addressed, {last or agents[0]})
        _add_random(out["random_robot"], addressed, agents)
        out["system"].no_speech += not any(turn.lines.values())
        for line in (line for lines in turn.lines.values() for line in lines):
            words = set(tokens(line))
            out["system"].lines += 1
            out["system"].repeated += any(_jaccard(words, w) >= REPEAT_JACCARD for w in said)
            said.append(words)
        if turn.acted:
            last = turn.acted[-1]
    return out


def _add_random(counts: CoordinationCounts, addressed: Sequence[str] | None, agents: Sequence[str]) -> None:
    """Adds the expectation of one uniformly random robot: fractional counts, no sampling noise."""
    counts.turns += 1
    if addressed:
        counts.named += 1
        share = sum(a in addressed for a in agents) / len(agents)
        counts.appropriate += share
        counts.right_only += share
    else:
        counts.implicit += 1


def _jaccard(a: set[str], b: set[str]) -> float:
    return len(a & b) / len(a | b) if a | b else 0.0


def coordination_summary(runs: Iterable[Mapping[str, Any]]) -> tuple[dict[str, dict[str, CoordinationCounts]],
                                                                     list[PairedComparison]]:
    """Counts summed per condition (system and baselines), and per-variation rates paired with vs without."""
    totals: dict[str, dict[str, CoordinationCounts]] = {}
    per_var: dict[str, dict[str, dict[str, float]]] = defaultdict(lambda: defaultdict(dict))
    for run in runs:
        if run["kind"] != "coordination":
            continue
        counts = coordination_counts(run)
        cond = totals.setdefault(run["condition"], {k: CoordinationCounts() for k in counts})
        for k, c in counts.items():
            for f in c.__dataclass_fields__:
                setattr(cond[k], f, getattr(cond[k], f) + getattr(c, f))
        for measure, value in counts["system"].rates().items():
            per_var[measure][run["condition"]][run["variation"]["id"]] = value
    paired = [pair(per_var[m], "coordinated", "uncoordinated", m)
              for m in ("overlap", "appropriate", "right_only", "no_reply", "no_speech")]
    return totals, paired
