"""``m2hri study report``: Markdown and PNG figures from the finished runs, mirroring the paper's figures.

Figures: per-trait recognition bars with Wilson 95% intervals, the chance line and the paper's human
rates beside ours (and the control block's rates); paired bars with vs without long-term memory and
with vs without the coordinator, marked with the significance both paired tests support.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from m2hri_edge.study.dialogue import load_dialogue
from m2hri_edge.study.judges import JUDGE_NAMES, LLM_JUDGES, PREREGISTERED
from m2hri_edge.study.measures import (
    BASELINES,
    OUTCOMES,
    PAPER_RECOGNITION,
    TRAIT_LETTER,
    CoordinationCounts,
    PairedComparison,
    Recognition,
    coordination_summary,
    memory_comparison,
    paired_recognition,
    personality_recognition,
    preregistered_judges,
)
from m2hri_edge.study.replies import check_dialogues
from m2hri_edge.study.runner import load_runs


def significance(p: float) -> str:
    """The usual stars: *** p < .001, ** p < .01, * p < .05, n.s. otherwise (and for a missing test)."""
    if not p == p:  # NaN: fewer than two pairs
        return "n.s."
    return "***" if p < 0.001 else "**" if p < 0.01 else "*" if p < 0.05 else "n.s."


def paired_mark(tests: Mapping[str, float]) -> str:
    """The mark both paired tests support: the larger of the t-test's and Wilcoxon's p values.

    A constant difference makes the t statistic infinite (p = 0) however few the pairs; Wilcoxon's exact
    p then still says how much a handful of pairs can show.
    """
    return significance(max(tests["p_t"], tests["p_w"]))


def _pct(x: float) -> str:
    return "-" if not x == x else f"{100 * x:.1f}%"


def _num(x: float) -> str:
    return "-" if not x == x else ("inf" if math.isinf(x) else f"{x:.3g}")


def write_report(runs_dir: Path, out: Path, *, judges: Mapping[str, Any] | None = None,
                 judge_of: Mapping[str, str] | None = None) -> Path:
    """Measures every finished run under ``runs_dir`` and writes ``out/report.md`` with its figures.

    ``judge_of`` reads a trait (a letter) with another judge's own trait score instead of its
    preregistered feature (``{"O": "style"}``); the report says which traits it moved.
    """
    features = dict(PREREGISTERED)
    for letter, name in (judge_of or {}).items():
        if letter not in PREREGISTERED:
            raise ValueError(
                f"judge for unknown trait {letter!r}, should be one of: {', '.join(PREREGISTERED)}"
            )
        if name not in JUDGE_NAMES or name in LLM_JUDGES:
            raise ValueError(
                f"judge {name!r} for {letter}: should be one of "
                f"{', '.join(n for n in JUDGE_NAMES if n not in LLM_JUDGES)} (the report runs no chat model)"
            )
        features[letter] = (name, letter)
    import matplotlib

    matplotlib.use("Agg")  # files only; no display on a CI machine
    runs = load_runs(runs_dir)
    if not runs:
        raise FileNotFoundError(
            f"{runs_dir}: no finished study runs (run `m2hri study run --block ...` first)"
        )
    out.mkdir(parents=True, exist_ok=True)
    personality = [r for r in runs if r["kind"] == "personality"]
    judges = (
        judges if judges is not None else (preregistered_judges(features=features) if personality else {})
    )
    sections = [_header(runs)]
    if personality:
        # the trait blocks' conditions (guided / unguided persona decoding) are measured apart; the
        # control block's equal robots are the same under every condition
        control = personality_recognition(personality, judges, control=True, features=features)
        by_condition: dict[str, list[Mapping[str, Any]]] = {}
        for run in personality:
            if not run["variation"]["expected"].get("control"):
                by_condition.setdefault(run["condition"], []).append(run)
        traits = {
            c: personality_recognition(rs, judges, features=features)
            for c, rs in sorted(by_condition.items())
        } or {"": {}}
        _plot_personality(traits, control, out / "personality.png")
        sections.append(_personality_md(traits, control, features))
        # every two conditions, paired on the scripts both ran (with three: guided, guided2, unguided)
        for first, second in itertools.combinations(sorted(by_condition), 2):
            sections.append(
                _paired_personality_md(paired_recognition(personality, judges, first, second, features))
            )
        sections.append(_reply_checks_md(personality, "Personality blocks"))
    if any(r["kind"] == "memory" for r in runs):
        scores, paired = memory_comparison(runs)
        _plot_paired(
            paired, ("with memory", "without memory"), "Memory block (session 2)", out / "memory.png"
        )
        sections.append(_memory_md(scores, paired))
    if any(r["kind"] == "coordination" for r in runs):
        totals, paired = coordination_summary(runs)
        _plot_paired(paired, ("with coordinator", "without"), "Coordination block", out / "coordination.png")
        sections.append(_coordination_md(totals, paired))
        sections.append(
            _reply_checks_md([r for r in runs if r["kind"] == "coordination"], "Coordination block")
        )
    path = out / "report.md"
    path.write_text("\n\n".join(sections) + "\n", encoding="utf-8")
    return path


def _header(runs: Sequence[Mapping[str, Any]]) -> str:
    used = sorted({(r["model"], r["config"], r["executor"]) for r in runs})
    lines = ["# Study report", "", f"{len(runs)} finished runs. Model and config used:", ""]
    lines += [f"- `{m}` from `{c}` (executor {e})" for m, c, e in used]
    seconds = [r["seconds"] for r in runs]
    lines += ["", f"Time per run: mean {sum(seconds) / len(seconds):.1f} s, max {max(seconds):.1f} s."]
    return "\n".join(lines)


def _personality_md(traits: Mapping[str, Mapping[str, Recognition]], control: Mapping[str, Recognition],
                    features: Mapping[str, tuple[str, str]]) -> str:
    """One table row per trait and condition (the condition column only when there are several)."""
    several = len(traits) > 1
    judged = ", ".join(f"{letter} `{judge}`" if (judge, f) == PREREGISTERED[letter]
                       else f"{letter} `{judge}` (not the preregistered `{PREREGISTERED[letter][0]}`)"
                       for letter, (judge, f) in features.items())
    rows = [
        "## Personality: which robot is the high one",
        "",
        "Judged by the preregistered feature per trait (`m2hri_edge.study.judges.PREREGISTERED`) from the "
        "robots' lines only; a tie or a silent robot counts as a miss. Chance is 50%. 95% Wilson intervals, "
        "two-sided binomial test against 0.5. Consistency: the share of turns whose verdict agrees with "
        f"the whole conversation's. Judges: {judged}.",
        "",
        "| trait | " + ("condition | " if several else "") + "runs | ours | 95% CI | p (vs chance) | ties | "
        "no lines | robot turns with speech | consistency | paper (people) | control block |",
        "|---|" + ("---|" if several else "") + "---|---|---|---|---|---|---|---|---|---|",
    ]
    for trait in TRAIT_LETTER:
        ctl = control.get(trait)
        ctl_txt = f"{_pct(ctl.accuracy)} (n={ctl.n})" if ctl else "-"
        for condition, recs in traits.items():
            head = f"| {trait} | " + (f"{condition} | " if several else "")
            rec = recs.get(trait)
            if rec is None:
                rows.append(
                    f"{head}0 | - | - | - | - | - | - | - | {_pct(PAPER_RECOGNITION[trait])} | {ctl_txt} |"
                )
                continue
            lo, hi = rec.ci
            rows.append(
                f"{head}{rec.n} | {_pct(rec.accuracy)} | {_pct(lo)}..{_pct(hi)} | {_num(rec.p_value)} | "
                f"{rec.ties} | {rec.no_lines} | {_pct(rec.speech_share)} | {_pct(rec.consistency)} | "
                f"{_pct(PAPER_RECOGNITION[trait])} | {ctl_txt} |"
            )
    if several:
        rows += ["", "All five traits: " + "; ".join(
            f"{c} {sum(r.correct for r in recs.values())}/{sum(r.n for r in recs.values())}"
            for c, recs in traits.items()) + "."]
    return "\n".join(rows + ["", "![per-trait recognition](personality.png)"])


def _paired_personality_md(paired: Any) -> str:
    if not paired.pairs:
        return f"No variation ran under both {paired.first} and {paired.second}: nothing to pair."
    return (
        f"Paired by variation (the same script under both conditions, {paired.pairs} pairs): recognised only "
        f"{paired.first} {paired.only_first}, only {paired.second} {paired.only_second}, both {paired.both}, "
        f"neither {paired.neither}; exact McNemar p = {_num(paired.p_value)} "
        f"({significance(paired.p_value)})."
    )


def _paired_rows(paired: Sequence[PairedComparison], labels: tuple[str, str]) -> list[str]:
    rows = [f"| measure | pairs | {labels[0]} | {labels[1]} | paired t (p) | Wilcoxon W (p) | d | mark |",
            "|---|---|---|---|---|---|---|---|"]
    for c in paired:
        t = c.tests
        rows.append(
            f"| {c.measure} | {c.n} | {_pct(c.mean(c.with_))} | {_pct(c.mean(c.without))} | "
            f"{_num(t['t'])} ({_num(t['p_t'])}) | {_num(t['w'])} ({_num(t['p_w'])}) | {_num(t['d'])} | "
            f"{paired_mark(t)} |"
        )
    return rows


def _memory_md(scores: Sequence[Any], paired: Sequence[PairedComparison]) -> str:
    by_cond: dict[str, list[Any]] = {}
    for s in scores:
        by_cond.setdefault(s.condition, []).append(s)
    rows = [
        "## Memory: preferences recalled in a fresh session",
        "",
        "Recall: the share of questions whose answer names the preference asked about (synonym and "
        "plural tolerant). Strict recall: one robot's line names it and says it to the user as the user's "
        '(not "my pet is called Mochi", not "Marta thinks ..."; the reply checker\'s perspective and '
        "answer checks). Awareness: the share of answers that use any of the user's stated preferences.",
        "",
    ]
    for cond, items in sorted(by_cond.items()):
        asked = sum(s.asked for s in items)
        rows.append(
            f"- {cond}: {sum(s.recalled for s in items)}/{asked} preferences recalled "
            f"(strict: {sum(s.strict_recalled for s in items)}/{asked}) over {len(items)} "
            f"variations; {sum(s.spoken for s in items)}/{asked} questions got a spoken answer at all"
        )
    return "\n".join(
        rows + ["", *_paired_rows(paired, ("memory on", "memory off")), "", "![memory](memory.png)"]
    )


def _coordination_md(totals: Mapping[str, Mapping[str, CoordinationCounts]],
                     paired: Sequence[PairedComparison]) -> str:
    rows = [
        "## Coordination: who answers",
        "",
        "Named turns address one robot by name. Overlap: more than one robot answered; appropriate: the "
        "addressed robot answered; right only: it alone answered. "
        "Implicit turns name nobody. No reply: no robot did anything; "
        "no speech: no robot said anything (a nod or cue at most), counting the planner's silent fallbacks. "
        "Baselines are computed on the same turns (random robot: its expected value).",
        "",
        "| condition | policy | named turns | overlap | "
        "appropriate | right only | implicit, >1 answer | no reply "
        "| no speech | repeated lines |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for cond, counts in sorted(totals.items()):
        # the most-recent-speaker baseline follows each
        # condition's own conversation, so each gets its baselines
        for policy in ("system", *BASELINES):
            r = counts[policy].rates()
            rows.append(f"| {cond} | {policy} | {counts[policy].named:g} | "
                        f"{_pct(r['overlap'])} | {_pct(r['appropriate'])} | {_pct(r['right_only'])} | "
                        f"{_pct(r['implicit_multiple'])} | {_pct(r['no_reply'])} | "
                        f"{_pct(r['no_speech']) if policy == 'system' else '-'} | "
                        f"{_pct(r['repeated']) if policy == 'system' else '-'} |")
    return "\n".join(rows + ["", *_outcomes_md(totals), "Per variation, paired:", "",
                             *_paired_rows(paired, ("with coordinator", "without")), "",
                             "![coordination](coordination.png)"])


def _outcomes_md(totals: Mapping[str, Mapping[str, CoordinationCounts]]) -> list[str]:
    """The coordinator's outcome shares per condition; nothing when no transcript logged any."""
    logged = {c: counts["system"] for c, counts in sorted(totals.items())
              if any(getattr(counts["system"], f"outcome_{k}") for k in OUTCOMES)}
    if not logged:
        return []
    rows = ["Outcomes of the coordinator's decisions (`coordinator.outcomes`), share of all turns; "
            "wait and unclear also as a share of the implicit turns:", "",
            f"| condition | {' | '.join(OUTCOMES)} | implicit: wait | implicit: unclear |",
            "|---|" + "---|" * (len(OUTCOMES) + 2)]
    for cond, c in logged.items():
        r = c.rates()
        cells = [_pct(r[f"outcome_{k}"]) for k in OUTCOMES] + [_pct(r[f"outcome_implicit_{k}"])
                                                            for k in ("wait", "unclear")]
        rows.append(f"| {cond} | {' | '.join(cells)} |")
    return [*rows, ""]


_SHOWN_CHECKS = ("non_sequitur", "persona_leak", "repetition", "perspective", "request_compliance",
                 "user_part", "answers")


def _reply_checks_md(runs: Sequence[Mapping[str, Any]], title: str) -> str:
    """The reply checker's rates per condition over every session transcript of ``runs``."""
    by_condition: dict[str, list[Any]] = {}
    for run in runs:
        folder = Path(run["folder"])
        by_condition.setdefault(run["condition"], []).extend(
            load_dialogue(folder / s["transcript"]) for s in run["sessions"])
    rows = [f"### {title}: what a listener hears (`m2hri eval replies`)", "",
            "Flagged / checked robot lines per check (request compliance: requests to a named robot not "
            "performed; answers: questions about a stated fact not answered to the user).", "",
            "| condition | robot lines | " + " | ".join(c.replace("_", " ") for c in _SHOWN_CHECKS) + " |",
            "|---|---|" + "---|" * len(_SHOWN_CHECKS)]
    for cond, dialogues in sorted(by_condition.items()):
        results = check_dialogues(dialogues)
        cells = [f"{len(results[c].findings)}/{results[c].checked}" +
                 (f" ({_pct(len(results[c].findings) / results[c].checked)})" if results[c].checked else "")
                 for c in _SHOWN_CHECKS]
        rows.append(f"| {cond} | {sum(len(d.lines) for d in dialogues)} | " + " | ".join(cells) + " |")
    return "\n".join(rows)


def _plot_personality(traits: Mapping[str, Mapping[str, Recognition]], control: Mapping[str, Recognition],
                      path: Path) -> None:
    import matplotlib.pyplot as plt
    import numpy as np

    names = list(TRAIT_LETTER)
    x = np.arange(len(names))
    groups = 2 + len(traits)  # the paper, each condition, the control block
    width = 0.8 / groups
    fig, ax = plt.subplots(figsize=(8, 4.8))
    ax.bar(
        x - 0.4 + width / 2,
        [PAPER_RECOGNITION[t] for t in names],
        width,
        label="paper (people)",
        color="#b0b0b0",
    )
    colours = ["#2f6db5", "#7fa8d9", "#1b3f6b", "#a3c4e8"]
    for i, (condition, recs) in enumerate(traits.items()):
        ours = [recs[t].accuracy if t in recs else 0.0 for t in names]
        err = [[max(0.0, recs[t].accuracy - recs[t].ci[0]) if t in recs else 0.0 for t in names],
               [max(0.0, recs[t].ci[1] - recs[t].accuracy) if t in recs else 0.0 for t in names]]
        label = f"ours, {condition} (judge)" if len(traits) > 1 else "ours (judge)"
        ax.bar(x - 0.4 + width * (i + 1.5), ours, width, yerr=err, capsize=3, label=label,
               color=colours[i % len(colours)])
    ax.bar(x + 0.4 - width / 2, [control[t].accuracy if t in control else 0.0 for t in names], width,
           label="control block (equal robots)", color="#e3a33b")
    ax.axhline(0.5, color="black", linestyle="--", linewidth=1, label="chance")
    counts = ["/".join(str(recs[t].n) if t in recs else "0" for recs in traits.values()) for t in names]
    ax.set_xticks(x, [f"{TRAIT_LETTER[t]}\n{t}\nn={n}" for t, n in zip(names, counts, strict=True)])
    ax.set_ylim(0, 1.05)
    ax.set_ylabel("high-trait robot recognised")
    ax.legend(fontsize=8, loc="upper center", ncol=3, bbox_to_anchor=(0.5, -0.25))
    ax.set_title("Trait recognition")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _plot_paired(paired: Sequence[PairedComparison], labels: tuple[str, str], title: str, path: Path) -> None:
    import matplotlib.pyplot as plt
    import numpy as np

    x = np.arange(len(paired))
    fig, ax = plt.subplots(figsize=(1.8 + 1.6 * len(paired), 4))
    with_ = [c.mean(c.with_) if c.n else 0.0 for c in paired]
    without = [c.mean(c.without) if c.n else 0.0 for c in paired]
    ax.bar(x - 0.2, with_, 0.4, label=labels[0], color="#2f6db5")
    ax.bar(x + 0.2, without, 0.4, label=labels[1], color="#b0b0b0")
    for i, c in enumerate(paired):
        top = max(with_[i], without[i])
        ax.text(i, top + 0.04, paired_mark(c.tests), ha="center", fontsize=10)
    ax.set_xticks(x, [f"{c.measure}\n(n={c.n})" for c in paired])
    ax.set_ylim(0, 1.15)
    ax.set_ylabel("share")
    ax.set_title(title)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
