"""Measures on hand-made transcripts with known answers, and the report written from a tiny set of runs."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import pytest

from m2hri_edge.study.judges import PREREGISTERED
from m2hri_edge.study.measures import (
    coordination_summary,
    memory_comparison,
    memory_score,
    mentions,
    personality_recognition,
    preregistered_judges,
    read_transcript,
)
from m2hri_edge.study.report import significance, write_report
from m2hri_edge.study.runner import load_runs

AGENTS = ["Nova", "Orion"]
# user text, robot -> what it did: spoken lines, gestures as "*wave*", acknowledgement cues as "cue:Hmm."
Turn = tuple[str, Mapping[str, Sequence[str]]]


def write_session(path: Path, turns: Sequence[Turn]) -> None:
    """A transcript in the session's JSONL format with only the records the measures read."""
    lines = [{"type": "session_start", "turn": 0, "agents": [{"name": a} for a in AGENTS]}]
    for t, (text, said) in enumerate(turns, 1):
        lines.append({"type": "user", "turn": t, "text": text})
        lines.append({"type": "decision", "turn": t, "decision": {"selected": list(said), "rule": "test"}})
        for agent, spoken in said.items():
            for line in spoken:
                action = ({"name": "gesture", "params": {"name": line.strip("*")}} if line.startswith("*")
                          else {"name": "speak", "params": {"text": line}})
                cue = line.startswith("cue:")
                if cue:
                    action = {"name": "speak", "params": {"text": line.removeprefix("cue:")}}
                lines.append({"type": "execution", "turn": t, "agent": agent, "cue": cue,
                              "result": {"agent": agent, "action": action, "ok": True}})
    path.write_text("".join(json.dumps(r) + "\n" for r in lines), encoding="utf-8")


def write_run(
    root: Path,
    block: str,
    kind: str,
    condition: str,
    vid: str,
    scripts: Sequence[Sequence[dict[str, Any]]],
    sessions: Sequence[Sequence[Turn]],
    expected: Mapping[str, Any],
    seconds: float = 1.0,
) -> Path:
    folder = root / block / condition / vid
    folder.mkdir(parents=True)
    for n, turns in enumerate(sessions, 1):
        write_session(folder / f"session-{n}.jsonl", turns)
    record = {
        "status": "done",
        "block": block,
        "kind": kind,
        "condition": condition,
        "agents": AGENTS,
        "variation": {
            "id": vid,
            "user_id": "alex",
            "sessions": [list(s) for s in scripts],
            "expected": dict(expected),
        },
        "sessions": [
            {"transcript": f"session-{n}.jsonl", "video": None} for n in range(1, len(sessions) + 1)
        ],
        "config": "configs/twin-ci.toml",
        "model": "test-model",
        "executor": "recording",
        "seconds": seconds,
    }
    (folder / "run.json").write_text(json.dumps(record), encoding="utf-8")
    return folder


def _turn(say: str, addressed: list[str] | None = None, recall: list[str] | None = None) -> dict[str, Any]:
    return {"say": say, "addressed": addressed, "recall": recall or []}


# -- memory -------------------------------------------------------------------------------------------------

PREFS = [{"category": "colour", "value": "teal", "forms": ["teal"]},
         {"category": "food", "value": "dumplings", "forms": ["dumplings"]},
         {"category": "activity", "value": "rock climbing", "forms": ["rock climbing", "climbing"]}]
STATED = [_turn("My favourite colour is teal."), _turn("I love dumplings."), _turn("I love rock climbing.")]
ASKED = [_turn("My colour?", recall=["teal"]), _turn("Dinner?", recall=["dumplings"]),
         _turn("What should I do?", recall=["rock climbing", "climbing"])]


def _memory_run(root: Path, condition: str, vid: str, answers: Sequence[str]) -> Path:
    s1 = [(t["say"], {"Nova": ["Nice!"]}) for t in STATED]
    s2 = [(t["say"], {"Orion": [a]} if a else {}) for t, a in zip(ASKED, answers, strict=True)]
    return write_run(
        root, "memory", "memory", condition, vid, [STATED, ASKED], [s1, s2], {"preferences": PREFS}
    )


def test_mentions_tolerates_plural_case_and_synonyms_but_not_parts_of_words() -> None:
    assert mentions("How about a Dumpling?", ["dumplings"])
    assert mentions("Maybe go climbing today", ["rock climbing", "climbing"])
    assert mentions("Tacos!", ["taco"]) and mentions("navy it is", ["navy blue", "navy"])
    assert not mentions("I like redwood trees", ["red"])
    assert not mentions("rock music", ["rock climbing"])


def test_memory_score_counts_each_answered_preference(tmp_path: Path) -> None:
    folder = _memory_run(
        tmp_path, "memory_on", "v0", ["Teal, of course!", "I suggest dumplings.", "Go read a book."]
    )
    (run,) = load_runs(tmp_path)
    assert run["folder"] == str(folder)
    score = memory_score(run)
    assert (score.recalled, score.asked, score.spoken) == (2, 3, 3)
    assert score.recall == pytest.approx(2 / 3) and score.awareness == pytest.approx(2 / 3)


def test_awareness_counts_any_preference_recall_only_the_asked_one(tmp_path: Path) -> None:
    _memory_run(tmp_path, "memory_on", "v0", ["You like dumplings.", "", "Teal climbing wall?"])
    score = memory_score(load_runs(tmp_path)[0])
    assert score.recall == pytest.approx(1 / 3)  # only the third question's answer names its own preference
    assert score.awareness == pytest.approx(
        2 / 3
    )  # the first answer uses a preference, just not the asked one
    assert score.spoken == 2  # nobody answered the second question


def test_strict_recall_wants_the_preference_said_to_the_user_as_the_users(tmp_path: Path) -> None:
    _memory_run(
        tmp_path,
        "memory_on",
        "v0",
        [
            "Yes, my favourite colour is teal.",
            "You love dumplings, so dumplings!",
            "Alex thinks you would enjoy climbing.",
        ],
    )
    score = memory_score(load_runs(tmp_path)[0])
    assert score.recalled == 3  # the lenient figure: each names its preference
    assert score.strict_recalled == 1 and score.strict_recall == pytest.approx(1 / 3)


def test_memory_comparison_pairs_variations_and_tests_the_difference(tmp_path: Path) -> None:
    on = [["teal", "dumplings", "climbing"], ["teal", "dumplings", "no idea"], ["teal", "sorry", "climbing"],
          ["teal", "dumplings", "climbing"]]
    for i, answers in enumerate(on):
        _memory_run(tmp_path, "memory_on", f"v{i}", answers)
        _memory_run(tmp_path, "memory_off", f"v{i}", ["I don't know.", "Pizza?", "Chess?"] if i != 1 else
                    ["I don't know.", "Dumplings?", "Chess?"])
    _memory_run(tmp_path, "memory_on", "v9", ["teal", "", ""])  # unpaired: no memory_off run
    scores, (recall, _, awareness) = memory_comparison(load_runs(tmp_path))
    assert len(scores) == 9 and recall.n == 4
    assert recall.with_ == pytest.approx([1, 2 / 3, 2 / 3, 1]) and recall.without == pytest.approx(
        [0, 1 / 3, 0, 0]
    )
    tests = recall.tests
    # differences 1, 1/3, 2/3, 1: mean 0.75, sd 0.319; t = d * sqrt(4)
    assert tests["t"] == pytest.approx(4.70, abs=0.01) and tests["p_t"] == pytest.approx(0.018, abs=0.001)
    assert tests["d"] == pytest.approx(tests["t"] / 2) and tests["p_w"] < 0.2
    assert awareness.mean(awareness.with_) > awareness.mean(awareness.without)


# -- personality --------------------------------------------------------------------------------------------

class CountingJudge:
    """Scores every trait by the number of exclamation marks per line: a judge with a known answer."""

    name = "counting"

    def features(self, lines: Sequence[str]) -> dict[str, float]:
        if not any(line.strip() for line in lines):
            from m2hri_edge.study.judge_base import NoLinesError

            raise NoLinesError("no lines")
        value = sum(line.count("!") for line in lines) / len(lines)
        return dict.fromkeys("OCEAN", value)

    def score(self, lines: Sequence[str]) -> dict[str, float]:
        return self.features(lines)


# every judge name the preregistration uses, each a CountingJudge
JUDGES = {name: CountingJudge() for name in {judge for judge, _ in PREREGISTERED.values()}}


def _personality_run(
    root: Path,
    block: str,
    vid: str,
    high: str,
    turns: Sequence[Mapping[str, Sequence[str]]],
    trait: str | None,
    condition: str = "default",
) -> None:
    script = [_turn(f"Nova and Orion, question {i}?", AGENTS) for i in range(len(turns))]
    write_run(
        root,
        block,
        "personality",
        condition,
        vid,
        [script],
        [[(s["say"], said) for s, said in zip(script, turns, strict=True)]],
        {
            "trait": trait,
            "high": high,
            "low": "Orion" if high == "Nova" else "Nova",
            "control": trait is None,
        },
    )


def test_recognition_counts_hits_ties_and_silent_robots_and_turn_consistency(tmp_path: Path) -> None:
    loud, calm = ["Wow!! Amazing!"], ["I see."]
    _personality_run(
        tmp_path, "extraversion", "v0", "Nova", [{"Nova": loud, "Orion": calm}] * 2, "extraversion"
    )
    _personality_run(tmp_path, "extraversion", "v1", "Orion", [{"Nova": calm, "Orion": loud},
                                                               {"Nova": loud, "Orion": calm},
                                                               {"Nova": calm, "Orion": loud}], "extraversion")
    _personality_run(tmp_path, "extraversion", "v2", "Nova", [{"Nova": calm, "Orion": calm}], "extraversion")
    _personality_run(tmp_path, "extraversion", "v3", "Orion", [{"Nova": loud}], "extraversion")
    _personality_run(tmp_path, "extraversion", "v4", "Orion", [{"Nova": loud, "Orion": calm}], "extraversion")
    rec = personality_recognition(load_runs(tmp_path), JUDGES)["extraversion"]
    assert (rec.n, rec.correct, rec.ties, rec.no_lines) == (5, 2, 1, 1)
    assert rec.accuracy == pytest.approx(0.4)
    assert (rec.robot_turns, rec.speaking_turns) == (2 * 8, 2 * 7 + 1)  # v3: Orion silent in its only turn
    lo, hi = rec.ci
    assert lo < 0.4 < hi and rec.p_value == pytest.approx(1.0)
    # v0: 2/2 turns agree; v1: 2/3; v2: the only turn ties as the whole does (1/1); v4: 1/1
    assert rec.consistency == pytest.approx((1 + 2 / 3 + 1 + 1) / 4)


def test_control_block_is_judged_on_every_trait_against_its_nominal_label(tmp_path: Path) -> None:
    _personality_run(tmp_path, "control", "v0", "Nova", [{"Nova": ["Great!"], "Orion": ["Fine."]}], None)
    _personality_run(tmp_path, "control", "v1", "Orion", [{"Nova": ["Great!"], "Orion": ["Fine."]}], None)
    _personality_run(
        tmp_path, "openness", "v0", "Nova", [{"Nova": ["Great!"], "Orion": ["Fine."]}], "openness"
    )
    runs = load_runs(tmp_path)
    control = personality_recognition(runs, JUDGES, control=True)
    assert set(control) == {"openness", "conscientiousness", "extraversion", "agreeableness", "neuroticism"}
    assert all(r.n == 2 and r.correct == 1 for r in control.values())  # the same robot wins both: 50%
    assert set(personality_recognition(runs, JUDGES)) == {"openness"}


# -- coordination -------------------------------------------------------------------------------------------

def _coordination_run(
    root: Path, condition: str, vid: str, answered: Sequence[Mapping[str, Sequence[str]]]
) -> None:
    script = [_turn("Nova, hi?", ["Nova"]), _turn("Orion, and you?", ["Orion"]), _turn("Anyone?"),
              _turn("Nova, sure?", ["Nova"])]
    write_run(root, "coordination", "coordination", condition, vid, [script],
              [[(s["say"], a) for s, a in zip(script, answered, strict=True)]], {})


def test_coordination_measures_and_baselines_on_known_turns(tmp_path: Path) -> None:
    _coordination_run(
        tmp_path,
        "coordinated",
        "v0",
        [
            {"Nova": ["Hello there."]},
            {"Orion": ["I agree with that."]},
            {"Nova": ["*nod*"]},
            {"Nova": ["Yes, quite sure."]},
        ],
    )
    _coordination_run(tmp_path, "uncoordinated", "v0", [{"Nova": ["Hello there."], "Orion": ["Hi."]},
                                                         {"Nova": ["Hello there."]}, {},
                                                         {"Orion": ["Not me."]}])
    totals, paired = coordination_summary(load_runs(tmp_path))
    good = totals["coordinated"]["system"].rates()
    assert (
        good["overlap"] == 0
        and good["appropriate"] == 1
        and good["right_only"] == 1
        and good["no_reply"] == 0
    )
    bad = totals["uncoordinated"]["system"]
    assert (bad.named, bad.overlap, bad.appropriate, bad.right_only, bad.no_reply) == (3, 1, 1, 0, 1)
    assert bad.repeated == 1 and bad.lines == 4  # "Hello there." said again in turn 2
    # a nod is a reply but not speech: coordinated turn 3; uncoordinated turn 3 had neither
    assert totals["coordinated"]["system"].no_speech == 1 and bad.no_speech == 1
    base = totals["coordinated"]
    assert base["both_answer"].rates()["overlap"] == 1 and base["both_answer"].rates()["right_only"] == 0
    assert base["random_robot"].rates()["right_only"] == pytest.approx(0.5)
    # most recent speaker: turn 1 nobody yet (first robot:
    # Nova, right), turn 2 Nova (wrong), turn 4 Nova (right)
    assert base["most_recent"].right_only == 2
    overlap = next(c for c in paired if c.measure == "overlap")
    assert overlap.with_ == [0.0] and overlap.without == pytest.approx([1 / 3])


def test_the_coordinators_outcomes_are_counted_and_reported(tmp_path: Path) -> None:
    said = [{"Nova": ["Hello there."]}, {"Orion": ["Me?"]}, {}, {"Nova": ["Yes."]}]
    _coordination_run(tmp_path, "coordinated", "v0", said)
    _coordination_run(tmp_path, "uncoordinated", "v0", said)  # the baseline logs no outcome
    run = next(r for r in load_runs(tmp_path) if r["condition"] == "coordinated")
    transcript = Path(run["folder"]) / run["sessions"][0]["transcript"]
    outcomes = iter(["answer", "wait", "unclear", "answer"])
    records = [json.loads(line) for line in transcript.read_text().splitlines()]
    for rec in records:
        if rec["type"] == "decision":
            rec["decision"]["outcome"] = next(outcomes)
    transcript.write_text("".join(json.dumps(r) + "\n" for r in records))
    totals, _ = coordination_summary(load_runs(tmp_path))
    r = totals["coordinated"]["system"].rates()
    assert (r["outcome_answer"], r["outcome_wait"], r["outcome_unclear"], r["outcome_silent"]) == (
        0.5, 0.25, 0.25, 0.0)
    assert r["outcome_implicit_unclear"] == 1.0 and r["outcome_implicit_wait"] == 0.0  # turn 3 names nobody
    assert totals["uncoordinated"]["system"].rates()["outcome_answer"] == 0.0
    md = write_report(tmp_path, tmp_path / "report", judges={}).read_text(encoding="utf-8")
    row = next(line for line in md.splitlines() if line.startswith("| coordinated | 50.0%"))
    assert row == "| coordinated | 50.0% | 0.0% | 25.0% | 25.0% | 0.0% | 0.0% | 100.0% |"
    assert "| uncoordinated | 0.0%" not in md  # no outcome logged: no row


def test_transcript_reader_keeps_gestures_and_cues_out_of_the_spoken_lines(tmp_path: Path) -> None:
    write_session(
        tmp_path / "s.jsonl", [("hi", {"Nova": ["cue:Ooh!", "*wave*", "Hello!"], "Orion": ["cue:Hmm."]})]
    )
    (turn,) = read_transcript(tmp_path / "s.jsonl")
    assert turn.acted == ("Nova", "Orion") and turn.lines == {"Nova": ("Hello!",)} and turn.answer == "Hello!"


# -- report -------------------------------------------------------------------------------------------------

def _tiny_study(root: Path) -> None:
    for i in range(3):
        _memory_run(root, "memory_on", f"v{i}", ["teal", "dumplings", "climbing" if i else "hmm"])
        _memory_run(root, "memory_off", f"v{i}", ["blue", "", "chess"])
        _coordination_run(
            root,
            "coordinated",
            f"v{i}",
            [{"Nova": ["Hi."]}, {"Orion": ["Yes."]}, {"Nova": ["Ok."]}, {"Nova": ["Sure."]}],
        )
        _coordination_run(
            root,
            "uncoordinated",
            f"v{i}",
            [
                {"Nova": ["Hi."], "Orion": ["Me too."]},
                {"Nova": ["No."]},
                {},
                {"Nova": ["Sure."], "Orion": ["Also."]},
            ],
        )
    for trait in ("openness", "neuroticism"):
        _personality_run(root, trait, "v0", "Nova", [{"Nova": ["Wow, what a wonderful idea!"],
                                                      "Orion": ["No. That is not sensible."]}], trait)
    _personality_run(
        root, "control", "v0", "Nova", [{"Nova": ["Sounds fine."], "Orion": ["Sounds fine to me."]}], None
    )


def test_report_writes_markdown_and_png_figures(tmp_path: Path) -> None:
    _tiny_study(tmp_path / "runs")
    path = write_report(tmp_path / "runs", tmp_path / "report", judges=preregistered_judges())
    text = path.read_text(encoding="utf-8")
    for png in ("personality.png", "memory.png", "coordination.png"):
        data = (tmp_path / "report" / png).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 5000, png
        assert f"({png})" in text
    assert "`test-model` from `configs/twin-ci.toml`" in text
    assert "93.3%" in text and "66.7%" in text  # the paper's human rates beside ours
    assert (
        f"O `{PREREGISTERED['O'][0]}`" in text and f"C `{PREREGISTERED['C'][0]}`" in text
    )  # which judge read each trait
    assert (
        "| recall | 3 | 88.9% | 0.0% |" in text and "| 4.62 | n.s. |" in text
    )  # Wilcoxon p = 0.25 with 3 pairs
    assert "| uncoordinated | system | 9 | 66.7% |" in text
    # the reply checker's rates per condition, under the personality and the coordination sections
    assert (
        "### Personality blocks: what a listener hears" in text and "### Coordination block: what a" in text
    )
    assert text.count("| robot lines | non sequitur | persona leak |") == 2


def test_report_shows_the_reply_checkers_rates_per_condition(tmp_path: Path) -> None:
    root = tmp_path / "runs"
    _coordination_run(
        root,
        "coordinated",
        "v0",
        [
            {"Nova": ["Hi, Alex!"]},
            {"Orion": ["I read books."]},
            {"Nova": ["Nothing much."]},
            {"Nova": ["Yes, quite sure."]},
        ],
    )
    _coordination_run(
        root,
        "uncoordinated",
        "v0",
        [
            {"Nova": ["Hi, Alex!"]},
            {"Orion": ["Good evening, Nova!"]},
            {"Nova": ["I'm here to assist you with any questions."]},
            {"Nova": ["Yes, quite sure."]},
        ],
    )
    text = write_report(root, tmp_path / "report", judges={}).read_text(encoding="utf-8")
    assert "| coordinated | 4 | 0/4 (0.0%) | 0/4 (0.0%) |" in text
    # Orion greeting Nova mid-conversation; Nova's assistant voice
    assert "| uncoordinated | 4 | 1/4 (25.0%) | 1/4 (25.0%) |" in text


def test_report_measures_each_condition_of_the_personality_blocks_apart(tmp_path: Path) -> None:
    loud, calm = ["Wow!! Amazing!"], ["I see."]
    root = tmp_path / "runs"
    for vid, high in (("v0", "Nova"), ("v1", "Orion")):
        low = "Orion" if high == "Nova" else "Nova"
        _personality_run(root, "extraversion", vid, high, [{high: loud, low: calm}], "extraversion", "guided")
        _personality_run(
            root, "extraversion", vid, high, [{high: calm, low: loud}], "extraversion", "unguided"
        )
    _personality_run(root, "control", "v0", "Nova", [{"Nova": loud, "Orion": calm}], None)
    text = write_report(root, tmp_path / "report", judges=JUDGES).read_text(encoding="utf-8")
    assert "| extraversion | guided | 2 | 100.0% |" in text
    assert "| extraversion | unguided | 2 | 0.0% |" in text
    assert "All five traits: guided 2/2; unguided 0/2." in text
    # v0 and v1 ran under both: recognised guided only, twice
    assert (
        "2 pairs): recognised only guided 2, only unguided 0, both 0, neither 0; exact McNemar p = 0.5"
        in text
    )
    assert "| openness | guided | 0 |" in text  # a trait with no runs still has its rows
    assert (tmp_path / "report" / "personality.png").read_bytes()[:4] == b"\x89PNG"


def test_report_pairs_every_two_of_three_conditions(tmp_path: Path) -> None:
    loud, calm = ["Wow!! Amazing!"], ["I see."]
    root = tmp_path / "runs"
    for vid, high in (("v0", "Nova"), ("v1", "Orion")):
        low = "Orion" if high == "Nova" else "Nova"
        for condition, said in (
            ("guided", (loud, calm)),
            ("guided2", (loud, calm)),
            ("unguided", (calm, loud)),
        ):
            _personality_run(root, "extraversion", vid, high, [{high: said[0], low: said[1]}], "extraversion",
                             condition)
    text = write_report(root, tmp_path / "report", judges=JUDGES).read_text(encoding="utf-8")
    assert "recognised only guided 0, only guided2 0, both 2, neither 0; exact McNemar p = 1" in text
    assert "recognised only guided 2, only unguided 0, both 0" in text
    assert "recognised only guided2 2, only unguided 0, both 0" in text


def test_report_on_an_empty_folder_says_what_to_run(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="no finished study runs"):
        write_report(tmp_path, tmp_path / "out")


def test_significance_marks() -> None:
    assert [significance(p) for p in (0.0001, 0.005, 0.03, 0.2, math.nan)] == [
        "***",
        "**",
        "*",
        "n.s.",
        "n.s.",
    ]


def test_report_command_writes_the_report(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from m2hri_edge.cli import main

    _tiny_study(tmp_path / "runs")
    assert main(["study", "report", "--runs", str(tmp_path / "runs"), "--out", str(tmp_path / "rep")]) == 0
    assert (tmp_path / "rep" / "report.md").is_file() and "wrote" in capsys.readouterr().out
    assert main(["study", "report", "--runs", str(tmp_path / "none"), "--out", str(tmp_path / "rep2")]) == 2
    assert "no finished study runs" in capsys.readouterr().err


# the open robot imagines in short words, the closed one uses longer ones: style's long-word share
# picks the closed robot, the preregistered style+embed the open one
_IMAGINES = ["Imagine a boat that can fly to the moon!", "What if we made up a new game with music?"]
_DECLINES = [
    "I think people should stick to normal hobbies, because they're familiar.",
    "I'd rather keep things simple.",
]


def test_report_reads_a_trait_with_another_judge_when_asked(tmp_path: Path) -> None:
    root = tmp_path / "runs"
    _personality_run(root, "openness", "v0", "Nova", [{"Nova": _IMAGINES, "Orion": _DECLINES}], "openness")
    preregistered = write_report(root, tmp_path / "pre").read_text(encoding="utf-8")
    by_style = write_report(root, tmp_path / "style", judge_of={"O": "style"}).read_text(encoding="utf-8")
    assert "| openness | 1 | 100.0% |" in preregistered and "| openness | 1 | 0.0% |" in by_style
    assert "O `style+embed`, C `style`" in preregistered
    assert "O `style` (not the preregistered `style+embed`), C `style`" in by_style


def test_report_names_a_bad_judge_request(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from m2hri_edge.cli import main

    root = tmp_path / "runs"
    _personality_run(root, "openness", "v0", "Nova", [{"Nova": _IMAGINES, "Orion": _DECLINES}], "openness")
    with pytest.raises(ValueError, match="unknown trait 'X'"):
        write_report(root, tmp_path / "r", judge_of={"X": "style"})
    with pytest.raises(ValueError, match="judge 'llm-bfi' for O: .*the report runs no chat model"):
        write_report(root, tmp_path / "r", judge_of={"O": "llm-bfi"})
    argv = ["study", "report", "--runs", str(root), "--out", str(tmp_path / "r")]
    assert main([*argv, "--judge", "O"]) == 2
    assert "should be TRAIT=JUDGE" in capsys.readouterr().err
    assert main([*argv, "--judge", "O=liwc"]) == 2
    assert "judge 'liwc' for O" in capsys.readouterr().err
    assert main([*argv, "--judge", "o=style"]) == 0  # a lower-case letter is the trait
    assert "(not the preregistered" in (tmp_path / "r" / "report.md").read_text(encoding="utf-8")
