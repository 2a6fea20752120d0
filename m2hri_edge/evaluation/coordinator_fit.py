"""Fits the coordinator's address weights on the training data's held-out days (never on eval data).

The addressee model is trained on the training days of ``../shared/train/coordination``; its validation days
(:func:`addressee_data.is_validation`) were never trained on, so they are where the coordinator learns how
much to trust it beside the other features. Only the address part (which robot) is fitted here: the training
data has no turns between people, so the respond part, tau and the priors come from a base weights file.

The balance between the two-way and the natural IRC items is chosen out of fold (folds are whole days):
the weighting whose weaker set beats its best single feature by the widest margin. The single feature's
figure is in sample and in its better direction, so the check errs against the combination.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from m2hri_edge.coordination.addressee_data import (
    TRAIN_FILES,
    DataError,
    day_of,
    is_validation,
    named_two_way_rows,
    strip_leading_names,
    training_files,
)
from m2hri_edge.coordination.scoring import ADDRESS_FEATURES, MODEL_FEATURES, ScoreModel
from m2hri_edge.datafiles import DataFileError, numbered_jsonl
from m2hri_edge.evaluation.coordination import (
    BALANCE_GRID,
    NOT_FITTED,
    PRIORS,
    Case,
    Item,
    _addressee_case,
    fit_conditional_logit,
)

if TYPE_CHECKING:
    from m2hri_edge.config import AppConfig
    from m2hri_edge.coordination.coordinator import Coordinator

FOLDS = 5
# the sets the check and the balance are judged on: where the trained model must earn its weight
CHECK_SETS = ("two_way", "irc_implicit")


def _without_vocatives(row: dict[str, Any]) -> dict[str, Any]:
    """The item with every line's opening vocative removed, as the two-way evaluation set was built."""
    names = (
        {str(c.get("speaker", "")) for c in row["context"]}
        | {str(row["speaker"])}
        | set(map(str, row["candidates"]))
    )
    context = [{**c, "text": strip_leading_names(str(c["text"]), names)} for c in row["context"]]
    return {**row, "context": context, "text": strip_leading_names(str(row["text"]), names)}


TWO_WAY_SOURCES = ("implicit", "named", "both")


def _files_read(two_way: str) -> tuple[str, ...]:
    """The training files a fit with these two-way items reads (the named ones come from the IRC file)."""
    return TRAIN_FILES[:1] if two_way == "named" else TRAIN_FILES


def load_validation_cases(
    folder: Path,
    *,
    share: float = 0.1,
    limit: int | None = None,
    two_way: str = "named",
    two_way_vocatives: bool = True,
) -> list[Case]:
    """The items of the training folder's validation days, as the coordinator sees them.

    ``two_way`` picks the two-candidate items: "implicit" the two-way file's (made from replies that named
    nobody), "named" the IRC file's replies that opened by naming their addressee, made the way the two-way
    evaluation set was (:func:`addressee_data.named_two_way_rows`: names removed, recency at chance), or
    "both". ``limit`` caps each source, taken from the start of its validation items. ``two_way_vocatives``
    False removes the opening ``name:`` of every line of the implicit two-way items.

    Raises:
        DataError: the folder or a file is missing, or an item is malformed (named with its file and line).
        ValueError: ``two_way`` is not one of TWO_WAY_SOURCES.
    """
    if two_way not in TWO_WAY_SOURCES:
        raise ValueError(f"two_way must be one of {', '.join(TWO_WAY_SOURCES)}, got {two_way!r}")
    cases: list[Case] = []
    irc_rows: list[dict[str, Any]] = []
    for task, path in training_files(folder):
        if path.name not in _files_read(two_way):
            continue
        rows = [
            (n, r)
            for n, r in numbered_jsonl(path, "addressee item", error=DataError)
            if is_validation(day_of(r), share)
        ]
        if task == "irc":
            irc_rows = [r for _, r in rows]
        for n, row in rows[:limit]:
            if task == "two_way" and not two_way_vocatives:
                row = _without_vocatives(row)
            cases.append(_validation_case(task, row, f"{path}: line {n}"))
    if two_way != "implicit":
        try:
            named = named_two_way_rows(irc_rows)[:limit]
        except (KeyError, TypeError, AttributeError) as exc:
            raise DataError(f"{folder / TRAIN_FILES[0]}: an item lacks {exc} or has the wrong type") from None
        cases += [_validation_case("two_way", row, f"{row['id']} (named two-way)") for row in named]
    if not cases:
        raise DataError(f"{folder}: no validation-day items in {', '.join(TRAIN_FILES)}")
    return cases


def _validation_case(task: str, row: dict[str, Any], where: str) -> Case:
    try:
        case = _addressee_case(task, row, where)
    except (DataFileError, KeyError, TypeError, AttributeError) as exc:
        raise DataError(f"{where}: not an addressee item ({exc})") from None
    return replace(case, group=day_of(row))


def _set_of(case: Case) -> str:
    return "two_way" if case.task == "two_way" else ("irc_implicit" if not case.explicit else "irc_explicit")


def _credit(x: np.ndarray, target: int, w: np.ndarray) -> float:
    """1/k when the target is among the k candidates tied at the top score x . w."""
    z = x @ w
    top = np.flatnonzero(np.isclose(z, z.max()))
    return 1.0 / len(top) if target in top else 0.0


def _masked(items: Sequence[Item]) -> list[np.ndarray]:
    """Feature rows with the name columns blanked (the rule layer decides names; they get priors)."""
    out = []
    for it in items:
        x = it.x.copy()
        for name in NOT_FITTED:
            x[:, ADDRESS_FEATURES.index(name)] = 0.0
        out.append(x)
    return out


def _weights(items: Sequence[Item], share: float, l2: float) -> np.ndarray:
    """Conditional-logit weights with the two-way items given ``share`` of the total loss."""
    n_two = sum(it.case.task == "two_way" for it in items)
    if 0 < n_two < len(items):
        weights = [
            len(items) * (share / n_two if it.case.task == "two_way" else (1 - share) / (len(items) - n_two))
            for it in items
        ]
    else:
        weights = None
    return fit_conditional_logit(_masked(items), [it.target for it in items], l2=l2, weights=weights)


def best_single(items: Sequence[Item]) -> tuple[str, float]:
    """The feature whose ranking alone (in its better direction, in sample) is right most often."""
    best = ("", 0.0)
    xs = _masked(items)
    for j, name in enumerate(ADDRESS_FEATURES):
        if not any(np.ptp(x[:, j]) > 0 for x in xs):
            continue
        unit = np.eye(len(ADDRESS_FEATURES))[j]
        for sign in (1.0, -1.0):
            credit = float(
                np.mean([_credit(x, it.target, sign * unit) for x, it in zip(xs, items, strict=True)])
            )
            if credit > best[1]:
                best = (name, credit)
    return best


def _day_folds(items: Sequence[Item]) -> list[int]:
    """Whole days dealt round-robin; with fewer days than folds, contiguous blocks of items."""
    days = sorted({it.case.group for it in items})
    if len(days) < FOLDS:
        return [i * FOLDS // len(items) for i in range(len(items))]
    fold = {d: i % FOLDS for i, d in enumerate(days)}
    return [fold[it.case.group] for it in items]


def out_of_fold(items: Sequence[Item], share: float, l2: float) -> list[float]:
    """Each item's top-score credit under weights fitted on the other days' items."""
    folds = _day_folds(items)
    credit = [0.0] * len(items)
    for k in range(FOLDS):
        train = [it for it, f in zip(items, folds, strict=True) if f != k]
        if not train:
            continue
        w = _weights(train, share, l2)
        for i, (it, f) in enumerate(zip(items, folds, strict=True)):
            if f == k:
                credit[i] = _credit(_masked([it])[0], it.target, w)
    return credit


def fit_address(
    items: Sequence[Item],
    base: ScoreModel,
    *,
    priors: Mapping[str, float],
    l2: float = 1.0,
    grid: Sequence[float] = BALANCE_GRID,
    drop: Sequence[str] = (),
) -> tuple[ScoreModel, dict[str, Any]]:
    """``base`` with its address part refitted on ``items`` (validation-day addressee items), and the figures.

    ``drop`` blanks features (e.g. the trained model's, for the coordinator without it).
    """
    items = [it for it in items if it.target >= 0]
    if drop:
        cols = [ADDRESS_FEATURES.index(d) for d in drop]
        items = [replace(it, x=_blank(it.x, cols)) for it in items]
    sets = {s: [i for i, it in enumerate(items) if _set_of(it.case) == s] for s in CHECK_SETS}
    sets = {s: v for s, v in sets.items() if v}
    singles = {s: best_single([items[i] for i in v]) for s, v in sets.items()}
    tried = []
    for share in grid:
        credit = out_of_fold(items, share, l2)
        per_set = {s: float(np.mean([credit[i] for i in v])) for s, v in sets.items()}
        margin = min((per_set[s] - singles[s][1] for s in sets), default=0.0)
        tried.append(
            {
                "two_way_share": share,
                "margin": round(margin, 4),
                **{s: round(c, 4) for s, c in per_set.items()},
            }
        )
    chosen = max(tried, key=lambda t: t["margin"])
    w = _weights(items, chosen["two_way_share"], l2)
    address = {k: float(v) for k, v in zip(ADDRESS_FEATURES, w, strict=True)}
    address.update({k: v for k, v in priors.items() if k not in drop})
    checks = {
        s: {
            "combination_out_of_fold": chosen[s],
            "best_single_feature": singles[s][0],
            "best_single_in_sample": round(singles[s][1], 4),
            "ok": chosen[s] >= singles[s][1] - 1e-9,
        }
        for s in sets
    }
    figures = {
        "items": len(items),
        "days": len({it.case.group for it in items}),
        "balance_tried": tried,
        "two_way_share": chosen["two_way_share"],
        "check": checks,
        "all_ok": all(c["ok"] for c in checks.values()),
    }
    return replace(base, address=address), figures


def _blank(x: np.ndarray, cols: Sequence[int]) -> np.ndarray:
    x = x.copy()
    x[:, list(cols)] = 0.0
    return x


@dataclass(frozen=True)
class Setup:
    """What a fit needs: the config, the base weights and a coordinator with the embedders loaded."""

    cfg: AppConfig
    base_file: Path
    base: ScoreModel
    setting: str  # the addressee model's config value ("" = none)
    coordinator: Coordinator


def prepare(config: str, base_weights: Path | None, addressee_model: str | None) -> Setup:
    """Loads the config, the base weights and the models.

    Raises:
        ValueError: a bad config, weights file or model setting (the message names it).
    """
    from m2hri_edge.backends.base import BackendError
    from m2hri_edge.backends.factory import make_embedder
    from m2hri_edge.config import load_config, resolve_path
    from m2hri_edge.coordination.addressee_model import load_addressee_model
    from m2hri_edge.evaluation.coordination import make_coordinator

    cfg = load_config(config)
    base_file = base_weights or resolve_path(cfg, cfg.coordinator.weights_file)
    try:
        base = ScoreModel.load(base_file)
    except ValueError as exc:
        raise ValueError(f"--base-weights: {exc}") from None
    setting = cfg.coordinator.addressee_model if addressee_model is None else addressee_model
    embedder = make_embedder(cfg.embed)
    try:
        addressee = load_addressee_model(setting, trunk_of=embedder)
    except BackendError as exc:
        raise ValueError(str(exc)) from None
    if addressee is not None:
        addressee.capacity = 200_000  # every line of the validation days stays cached
    return Setup(cfg, Path(base_file), base, setting, make_coordinator(embedder, addressee=addressee))


def respond_origin(base: Mapping[str, Any]) -> dict[str, Any]:
    """Where the kept respond part and tau were fitted: the base's own record of it, else the base's fit."""
    return {
        "respond_and_tau_fitted_by": base.get("respond_and_tau_fitted_by", base.get("fitted_by", "")),
        "respond_and_tau_data": base.get("respond_and_tau_data", base.get("data", "")),
    }


def run(
    setup: Setup, cases: Sequence[Case], out: Path, *, l2: float, command: str, two_way: str = "named"
) -> dict[str, Any]:
    """Featurizes ``cases``, fits with and without the trained model's features, writes ``out``."""
    import hashlib
    import sys

    from m2hri_edge.evaluation.coordination import featurize_all, stderr_progress

    items = featurize_all(setup.coordinator, cases, progress=stderr_progress)
    model, figures = fit_address(items, setup.base, priors=PRIORS, l2=l2)
    _, without = fit_address(items, setup.base, priors=PRIORS, l2=l2, drop=MODEL_FEATURES)
    addressee = setup.coordinator.addressee
    model = replace(
        model,
        provenance={
            "fitted_by": command,
            "data": f"training validation days: {', '.join(_files_read(two_way))} (two-way items: {two_way})",
            "turns": figures["items"],
            "days": figures["days"],
            "embedder": setup.cfg.embed.model,
            "addressee_model": setup.setting or "none",
            "addressee_model_sha256": hashlib.sha256(addressee.adapter.read_bytes()).hexdigest()
            if addressee
            else "",
            "respond_and_tau_from": str(setup.base_file),
            **respond_origin(setup.base.provenance),
            "two_way_share": figures["two_way_share"],
            **{f"oof_{s}_top_score": c["combination_out_of_fold"] for s, c in figures["check"].items()},
            "priors": ", ".join(f"{k}={v}" for k, v in PRIORS.items()) + " (not in the data; set by hand)",
        },
    )
    model.save(
        out,
        header="Coordinator weights: address part fitted on the training data's validation days\n"
        "(never on eval data); respond part and tau kept from respond_and_tau_from.",
    )
    for name, fig in (("with the trained model", figures), ("without it", without)):
        for s, c in fig["check"].items():
            verdict = "ok" if c["ok"] else "WORSE than"
            print(
                f"  {name}: {s} combination {c['combination_out_of_fold']:.4f} (out of fold) {verdict} best "
                f"single feature {c['best_single_feature']} {c['best_single_in_sample']:.4f}",
                file=sys.stderr,
            )
    return {
        "weights": str(out),
        "with_model": figures,
        "without_model": without,
        "address_weights": {k: round(v, 3) for k, v in model.address.items()},
    }
