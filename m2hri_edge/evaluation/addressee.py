"""The addressee model beside the coordination report: the trained model alone, each single feature,
the outcome counts and decide()'s latency. All out of fold where anything is fitted (see evaluation.py).
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from m2hri_edge.coordination.coordinator import Coordinator
from m2hri_edge.coordination.scoring import ADDRESS_FEATURES, RESPOND_FEATURES, ScoreModel, fit_logistic
from m2hri_edge.evaluation.coordination import (
    FOLDS,
    Case,
    Item,
    Predictions,
    _inputs,
    choose_tau,
    fit_conditional_logit,
    fold_of,
    respond_measures,
)

# the three evaluation sets of the check, and the address subsets reported
ADDRESS_SETS: dict[str, Callable[[Case], bool]] = {
    "two_way": lambda c: c.task == "two_way",
    "irc": lambda c: c.task == "irc",
    "irc_implicit": lambda c: c.task == "irc" and not c.explicit,
}


def _tie_credit(values: np.ndarray, target: int) -> float:
    """1/k when the target is among the k agents sharing the top value (a random pick among ties)."""
    top = np.flatnonzero(np.isclose(values, values.max()))
    return 1.0 / len(top) if target in top else 0.0


def model_alone(items: Sequence[Item]) -> dict[str, float]:
    """Accuracy of the trained model's top candidate, on each address set (ties split)."""
    col = ADDRESS_FEATURES.index("addressee")
    out = {}
    for name, keep in ADDRESS_SETS.items():
        chosen = [it for it in items if keep(it.case) and it.target >= 0]
        if chosen:
            out[name] = round(float(np.mean([_tie_credit(it.x[:, col], it.target) for it in chosen])), 4)
    return out


def _single_address(items: Sequence[Item], folds: list[int], col: int) -> list[float]:
    """Out-of-fold credit of one address feature, its sign fitted on the other folds."""
    credit = [0.0] * len(items)
    addr = [i for i, it in enumerate(items) if it.case.task != "hospital" and it.target >= 0]
    for k in range(FOLDS):
        train = [items[i] for i in addr if folds[i] != k]
        w = (
            fit_conditional_logit([it.x[:, [col]] for it in train], [it.target for it in train])[0]
            if train
            else 1.0
        )
        for i in addr:
            if folds[i] == k:
                credit[i] = _tie_credit(w * items[i].x[:, col], items[i].target)
    return credit


def _single_respond(items: Sequence[Item], folds: list[int], col: int) -> dict[str, float]:
    """Out-of-fold respond measures of one turn feature, with tau chosen by the coordinator's rule."""
    resp = [i for i, it in enumerate(items) if it.case.task == "hospital"]
    answered = {}
    for k in range(FOLDS):
        train = [items[i] for i in resp if folds[i] != k]
        if not train:
            continue
        w, b = fit_logistic(np.array([[it.turn_x[col]] for it in train]),
                            np.array([float(it.target >= 0) for it in train]))
        model = ScoreModel({RESPOND_FEATURES[col]: float(w[0])}, b, {}, 0.5)
        tau = choose_tau(train, model)
        for i in resp:
            if folds[i] == k:
                answered[i] = model.p_respond({RESPOND_FEATURES[col]: items[i].turn_x[col]}) >= tau
    truth = np.array([items[i].target >= 0 for i in resp])
    return respond_measures(np.array([answered.get(i, True) for i in resp]), truth)


def single_feature_check(items: Sequence[Item], pred: Predictions) -> dict[str, Any]:
    """The fitted combination against its best single feature on each set: which robot is ranked first
    (address sets; ties among a single feature's values split) and silence F1 (hospital), out of fold."""
    folds = fold_of([it.case for it in items])
    out: dict[str, Any] = {}
    varied = [j for j, f in enumerate(ADDRESS_FEATURES)
              if any(np.ptp(it.x[:, j]) > 0 for it in items if it.case.task != "hospital")]
    credits = {ADDRESS_FEATURES[j]: _single_address(items, folds, j) for j in varied}
    for name, keep in ADDRESS_SETS.items():
        idx = [i for i, it in enumerate(items) if keep(it.case) and it.target >= 0]
        if not idx:
            continue
        singles = {f: float(np.mean([c[i] for i in idx])) for f, c in credits.items()}
        best = max(singles, key=lambda f: singles[f]) if singles else ""
        combo = float(np.mean([pred.outcomes[i] == "right_only" for i in idx]))
        ranked = float(np.mean([pred.picks[i] == items[i].target for i in idx]))
        top = singles.get(best, 0.0)
        # ok: the combination's ranking (its top-scored robot) is at least the best single feature's;
        # right_only also pays for turns the respond part leaves unanswered
        out[name] = {"combination_top_score": round(ranked, 4), "combination_right_only": round(combo, 4),
                     "best_single_feature": best, "best_single": round(top, 4), "ok": ranked >= top - 1e-9,
                     "right_only_ok": combo >= top - 1e-9}
    hospital = [i for i, it in enumerate(items) if it.case.task == "hospital"]
    if hospital:
        truth = np.array([items[i].target >= 0 for i in hospital])
        respond = respond_measures(np.array([pred.outcomes[i] != "neither" for i in hospital]), truth)
        by_feature = {
            RESPOND_FEATURES[j]: _single_respond(items, folds, j)
            for j in range(len(RESPOND_FEATURES))
            if np.ptp([items[i].turn_x[j] for i in hospital]) > 0
        }
        best = max(by_feature, key=lambda f: by_feature[f]["silence_f1"]) if by_feature else ""
        single = by_feature[best] if best else {"silence_f1": 0.0, "answer_recall": 0.0}
        out["hospital"] = {"combination_silence_f1": round(respond["silence_f1"], 4),
                           "combination_answer_recall": round(respond["answer_recall"], 4),
                           "best_single_feature": best,
                           "best_single_silence_f1": round(single["silence_f1"], 4),
                           "best_single_answer_recall": round(single["answer_recall"], 4),
                           "ok": not best or respond["silence_f1"] >= single["silence_f1"] - 1e-9}
    out["all_ok"] = all(v["ok"] for v in out.values() if isinstance(v, dict))
    return out


def outcome_counts(items: Sequence[Item], pred: Predictions) -> dict[str, dict[str, float]]:
    """Share of each Decision.outcome per task, and how often a wait / unclear was warranted: the waiting
    robot was the one meant (the selected one was wrong), or the unclear turn was meant for the robots."""
    out = {}
    for task in ("two_way", "irc", "hospital"):
        idx = [i for i, it in enumerate(items) if it.case.task == task]
        if not idx:
            continue
        counts = Counter(pred.labels[i] for i in idx)
        out[task] = {k: round(v / len(idx), 4) for k, v in sorted(counts.items())} | {"n": len(idx)}
        warranted: tuple[tuple[str, Callable[[int], bool]], ...] = (
            ("wait", lambda i: pred.standby[i] in items[i].case.targets),
            ("unclear", lambda i: bool(items[i].case.targets)),
        )
        for label, right in warranted:
            chosen = [i for i in idx if pred.labels[i] == label]
            if chosen:
                out[task][f"{label}_warranted"] = round(float(np.mean([right(i) for i in chosen])), 4)
    return out


def decide_latency(make: Callable[[], Coordinator], cases: Sequence[Case], n: int = 200,
                   new_lines: int = 2) -> dict[str, float]:
    """decide() on ``n`` turns, as a live session meets them: the context was embedded in earlier turns
    except its last ``new_lines`` lines (what was said since the last decision). The live figures
    (``p50_ms``, ``p95_ms``) give those lines to ``heard()`` first, as the session does while a robot speaks,
    so the timed call embeds the user's words; the ``unheard_`` figures embed them in the timed call too
    (a user who speaks before the background embedding is done). Caches start empty for each."""
    out: dict[str, float] = {"turns": 0, "new_lines_per_turn": new_lines}
    for label, heard in (("", True), ("unheard_", False)):
        coordinator = make()
        times = []
        for case in list(cases)[:n]:
            cands, wm = _inputs(case)
            cut = max(0, len(case.context) - new_lines)
            seen = [t for _, t in case.context[:cut]]
            coordinator.similarity.vectors(seen)
            if coordinator.addressee is not None:
                coordinator.addressee.warm(seen)
            if heard:
                for future in [coordinator.heard(t) for _, t in case.context[cut:]]:
                    if future is not None:
                        future.result()
            start = time.perf_counter()
            coordinator.decide(len(case.context), case.text, cands, wm)
            times.append(time.perf_counter() - start)
        coordinator.close()
        ms = np.array(times) * 1000
        out |= {"turns": len(ms), f"{label}p50_ms": round(float(np.percentile(ms, 50)), 1),
                f"{label}p95_ms": round(float(np.percentile(ms, 95)), 1),
                f"{label}max_ms": round(float(ms.max()), 1)}
    return out
