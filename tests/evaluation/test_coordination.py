"""The coordination evaluation's fitting and measuring helpers: conditional logit, folds, the data readers."""

from __future__ import annotations

import json

import numpy as np
import pytest

from m2hri_edge.coordination.scoring import ADDRESS_FEATURES, RESPOND_FEATURES
from m2hri_edge.evaluation.coordination import (
    Case,
    Item,
    fit_conditional_logit,
    fold_of,
    load_cases,
    respond_measures,
)


def test_conditional_logit_recovers_the_signal():
    rng = np.random.default_rng(1)
    groups, targets = [], []
    for _ in range(400):
        x = rng.normal(size=(3, 2))
        p = np.exp(x @ [2.0, 0.0])
        groups.append(x)
        targets.append(int(rng.choice(3, p=p / p.sum())))
    w = fit_conditional_logit(groups, targets, l2=0.1)
    assert 1.4 < w[0] < 2.6 and abs(w[1]) < 0.4
    # weighting a group to zero removes it from the fit
    w0 = fit_conditional_logit(groups + [np.array([[0.0, 5.0], [0.0, -5.0]])], targets + [0], l2=0.1,
                               weights=[1.0] * 400 + [0.0])
    assert w0 == pytest.approx(w, abs=1e-6)


def test_respond_measures():
    answered = np.array([True, True, False, False, True])
    addressed = np.array([True, False, False, True, True])
    m = respond_measures(answered, addressed)
    assert m["answer_recall"] == pytest.approx(2 / 3) and m["silence_precision"] == pytest.approx(1 / 2)
    assert m["interruption_rate"] == pytest.approx(1 / 2) and m["silence_recall"] == pytest.approx(1 / 2)


def test_folds_keep_a_dialogue_together():
    cases = [Case("hospital", f"d{i % 7}", "Pat", "hi", ("ARI",), (), ()) for i in range(40)]
    folds = fold_of(cases)
    for g in {c.group for c in cases}:
        assert len({f for c, f in zip(cases, folds, strict=True) if c.group == g}) == 1
    assert len(set(folds)) == 5


def test_bad_dev_data_names_the_file_and_line(tmp_path):
    item = {"context": [], "speaker": "u", "text": "hi", "candidates": ["a", "b"], "addressee": "a"}
    (tmp_path / "addressee_2way_dev.jsonl").write_text(json.dumps(item) + "\n{oops\n")
    with pytest.raises(ValueError, match=r"addressee_2way_dev.jsonl: line 2: not JSON"):
        load_cases(tmp_path, tasks=("two_way",))
    (tmp_path / "addressee_2way_dev.jsonl").write_text(json.dumps({"id": "x1", "speaker": "a"}) + "\n")
    with pytest.raises(ValueError, match=r"line 1: the addressee item lacks 'context', 'text'"):
        load_cases(tmp_path, tasks=("two_way",))
    with pytest.raises(ValueError, match="hri_hospital_dev: no such hospital dialogue file or folder"):
        load_cases(tmp_path, tasks=("hospital",))


def _address_item(task: str, explicit: bool, x: np.ndarray, target: int) -> Item:
    case = Case(task, "g", "u", "t", ("A", "B"), (), (("A", "B")[target],), explicit)
    return Item(case, np.zeros(len(RESPOND_FEATURES)), x, target)


def test_the_address_fit_is_not_worse_than_its_best_single_feature_on_either_set():
    """Recency is informative in natural IRC and worthless (by construction) on the two-way set; an equal
    weighting keeps a recency weight that puts two-way below the addressee model alone."""
    from m2hri_edge.evaluation.coordination import BALANCE_GRID, _best_single, _ranking_credit, fit

    rng = np.random.default_rng(0)
    col = {f: ADDRESS_FEATURES.index(f) for f in ("addressee", "recency")}
    items = []
    for task, n, recency_right in (("two_way", 400, 0.5), ("irc", 400, 0.8)):
        for _ in range(n):
            x = np.zeros((2, len(ADDRESS_FEATURES)))
            target = int(rng.integers(2))
            x[target, col["addressee"]] = rng.normal(0.3, 0.3)
            x[1 - target, col["addressee"]] = rng.normal(0.0, 0.3)
            recent = target if rng.random() < recency_right else 1 - target
            x[recent, col["recency"]] = 1.0
            items.append(_address_item(task, False, x, target))
    model = fit(items, grid=BALANCE_GRID)
    assert fit(items).provenance["two_way_share"] == 0.5  # the default weighs each set the same
    w = np.array([model.address.get(f, 0.0) for f in ADDRESS_FEATURES])
    equal = fit_conditional_logit([it.x for it in items], [it.target for it in items])
    two_way = [it for it in items if it.case.task == "two_way"]
    xs, ts = [it.x for it in two_way], [it.target for it in two_way]
    assert _ranking_credit(xs, ts, equal) < _best_single(xs, ts)  # the failure the balanced fit avoids
    for task in ("two_way", "irc"):
        chosen = [it for it in items if it.case.task == task]
        xs, ts = [it.x for it in chosen], [it.target for it in chosen]
        assert _ranking_credit(xs, ts, w) >= _best_single(xs, ts) - 1e-9, task
    assert model.provenance["two_way_share"] > 0.5
