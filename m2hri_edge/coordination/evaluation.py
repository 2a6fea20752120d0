"""Fits and measures the coordinator on external dev data (``../shared/eval/coordination``).

Two tasks, mapped onto robots:
- addressee (Ubuntu IRC, two candidates): the two candidates play the two robots; their lines in
  the context are "what each robot said"; the item's text is the user's turn. Target: which one is
  addressed.
- respond or stay silent (hospital dialogues): the robot ARI is the one agent; a human turn
  addressed to ARI needs an answer, a turn between the humans needs silence.

The same feature code as at run time (:class:`~m2hri_edge.coordination.coordinator.Coordinator`)
computes x_i; a logistic model is fitted on both tasks together, tau on the respond/silent task,
and accuracies are reported with 5-fold cross-validation so the figures are not fitted on
themselves.
"""

from __future__ import annotations

import json
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from m2hri_edge.backends.base import ChatBackend, Embedder
from m2hri_edge.config import CoordinatorConfig
from m2hri_edge.coordination.coordinator import _ANYONE, Candidate, Coordinator, LLMProbeError, llm_probe
from m2hri_edge.coordination.scoring import (
    ADDRESS_FEATURES,
    RESPOND_FEATURES,
    ScoreModel,
    SimilarityCache,
    fit_logistic,
)
from m2hri_edge.types import Observation, Utterance
from m2hri_edge.working_memory import WorkingMemory

# Address features whose dev-data signal is an artefact: the IRC corpus had leading name mentions
# removed (a few replies even start with the *other* candidate's name), so a fitted weight for
# names would be negative. At run time the rule layer decides named turns; these get priors.
NOT_FITTED = ("named", "other_named")

_HOSPITAL_LINE = re.compile(r"^(\d+)\s+(\w+)->([\w+]+):\s*(.*?)\s*@.*\$\s*$")


@dataclass(frozen=True)
class Item:
    """One decision to score: per-agent features and which agents should answer."""

    task: str  # "addressee" (which agent) or "respond" (anyone at all)
    agents: tuple[str, ...]
    turn_x: np.ndarray  # (n_respond_features,)
    x: np.ndarray  # (n_agents, n_address_features)
    y: np.ndarray  # (n_agents,) 1 = should answer


def _memory(lines: Sequence[tuple[str, str]]) -> WorkingMemory:
    wm = WorkingMemory(k=len(lines) + 1)
    for i, (speaker, text) in enumerate(lines):
        wm.add(Utterance(speaker, text, i))
    return wm


def _items_for(
    coordinator: Coordinator, task: str, text: str, agents: Sequence[str], context: Sequence[tuple[str, str]],
    targets: Sequence[str], chat: ChatBackend | None,
) -> Item:
    from m2hri_edge.coordination.addressing import find_addressing

    cands = [Candidate(a, (), Observation(a, 0, "user", text), 0.0) for a in agents]
    wm = _memory(context)
    addressing = find_addressing(text, {a: (a,) for a in agents}, coordinator.cfg.name_match_threshold)
    turn_x, feats = coordinator.features(text, cands, wm, addressing)
    if chat is not None:
        try:
            probs = llm_probe(chat, text, list(agents), wm.lines())
            turn_x["llm_respond"] = probs[_ANYONE] - 0.5
            for a in agents:
                feats[a]["llm_share"] = probs[a] - 1.0 / len(agents)
        except LLMProbeError:
            pass
    tx = np.array([turn_x[f] for f in RESPOND_FEATURES], dtype=np.float64)
    x = np.array([[feats[a][f] for f in ADDRESS_FEATURES] for a in agents], dtype=np.float64)
    y = np.array([float(a in targets) for a in agents])
    return Item(task, tuple(agents), tx, x, y)


def load_items(data: Path, embedder: Embedder, *, limit: int | None = None, chat: ChatBackend | None = None) -> list[Item]:
    """Reads both dev sets into feature items (``limit`` caps each task)."""
    dummy = ScoreModel({}, 0.0, {}, 0.5)
    coordinator = Coordinator(CoordinatorConfig(), dummy, SimilarityCache(embedder, capacity=4096))
    items: list[Item] = []
    path = data / "addressee_2way_dev.jsonl"
    if not path.is_file():
        raise FileNotFoundError(f"{path} not found; pass --data pointing at the eval/coordination folder")
    rows = [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines() if line.strip()]
    for row in rows[:limit]:
        ctx = [(c["speaker"], c["text"]) for c in row["context"]]
        items.append(_items_for(coordinator, "addressee", row["text"], row["candidates"], ctx, [row["addressee"]], chat))
    n_hospital = 0
    for dialogue in sorted((data / "hri_hospital_dev").glob("*.txt")):
        lines = []
        for raw in dialogue.read_text(encoding="utf-8").splitlines():
            m = _HOSPITAL_LINE.match(raw.strip())
            if m:
                lines.append((m.group(2), m.group(3).split("+"), m.group(4)))
        for i, (speaker, addressees, text) in enumerate(lines):
            if speaker == "ARI" or (limit is not None and n_hospital >= limit):
                continue
            ctx = [(s, t) for s, _, t in lines[max(0, i - 8):i]]
            items.append(_items_for(coordinator, "respond", text, ["ARI"], ctx,
                                    ["ARI"] if "ARI" in addressees else [], chat))
            n_hospital += 1
    return items


def _fit(items: Sequence[Item], l2: float) -> ScoreModel:
    """Respond part on the respond task; address part as a conditional logit on the addressee task."""
    resp = [it for it in items if it.task == "respond"]
    addr = [it for it in items if it.task == "addressee"]
    respond, bias = {}, 0.0
    if resp:
        w, bias = fit_logistic(np.vstack([it.turn_x for it in resp]), np.array([it.y[0] for it in resp]), l2=l2)
        respond = dict(zip(RESPOND_FEATURES, map(float, w), strict=True))
    address = {}
    if addr:
        # two candidates: P(first is the addressee) = sigmoid(w . (x_first - x_second)), no intercept
        diffs = np.vstack([it.x[0] - it.x[1] for it in addr])
        for name in NOT_FITTED:
            diffs[:, ADDRESS_FEATURES.index(name)] = 0.0
        target = np.array([it.y[0] for it in addr])
        w, _ = fit_logistic(diffs, target, l2=l2, intercept=False)
        address = dict(zip(ADDRESS_FEATURES, map(float, w), strict=True))
    model = ScoreModel(respond, bias, address, 0.5)
    return ScoreModel(respond, bias, address, _choose_tau(resp, model))


def _choose_tau(resp: Sequence[Item], model: ScoreModel) -> float:
    """tau maximizing balanced accuracy of respond-or-silent."""
    if not resp:
        return 0.5
    scores = np.array([_respond_score(it, model) for it in resp])
    truth = np.array([it.y[0] for it in resp]) > 0.5
    best, best_tau = -1.0, 0.5
    for tau in np.unique(np.round(scores, 3)):
        pred = scores >= tau
        tpr = (pred & truth).sum() / max(1, truth.sum())
        tnr = (~pred & ~truth).sum() / max(1, (~truth).sum())
        if (tpr + tnr) / 2 > best:
            best, best_tau = (tpr + tnr) / 2, float(tau)
    return best_tau


def _respond_score(it: Item, model: ScoreModel) -> float:
    return model.p_respond(dict(zip(RESPOND_FEATURES, it.turn_x, strict=True)))


def _address_pick(it: Item, model: ScoreModel) -> int:
    per = {a: dict(zip(ADDRESS_FEATURES, row, strict=True)) for a, row in zip(it.agents, it.x, strict=True)}
    shares = model.shares(per)
    return int(np.argmax([shares[a] for a in it.agents]))


def measure(items: Sequence[Item], model: ScoreModel) -> dict[str, float]:
    """Addressee accuracy, respond/silent accuracy and silence precision/recall."""
    out: dict[str, float] = {}
    addr = [it for it in items if it.task == "addressee"]
    if addr:
        out["addressee_accuracy"] = float(np.mean([_address_pick(it, model) == int(np.argmax(it.y)) for it in addr]))
        out["addressee_n"] = len(addr)
    resp = [it for it in items if it.task == "respond"]
    if resp:
        pred = np.array([_respond_score(it, model) >= model.tau for it in resp])
        truth = np.array([it.y[0] > 0.5 for it in resp])
        out["respond_accuracy"] = float(np.mean(pred == truth))
        out["always_respond_accuracy"] = float(np.mean(truth))
        silent = ~pred
        out["silence_precision"] = float((silent & ~truth).sum() / max(1, silent.sum()))
        out["silence_recall"] = float((silent & ~truth).sum() / max(1, (~truth).sum()))
        out["respond_n"] = len(resp)
    return out


def cross_validate(items: Sequence[Item], *, folds: int = 5, l2: float = 1.0, seed: int = 0) -> dict[str, float]:
    """Out-of-fold figures: each item is judged by a model (and tau) fitted without it."""
    rng = np.random.default_rng(seed)
    order = rng.permutation(len(items))
    totals: dict[str, list[float]] = {}
    counts: dict[str, float] = {}
    for k in range(folds):
        test_idx = set(order[k::folds].tolist())
        train = [it for i, it in enumerate(items) if i not in test_idx]
        test = [items[i] for i in sorted(test_idx)]
        model = _fit(train, l2)
        for key, v in measure(test, model).items():
            if key.endswith("_n"):
                counts[key] = counts.get(key, 0) + v
            else:
                weight = sum(1 for it in test if it.task == ("addressee" if key.startswith("addressee") else "respond"))
                totals.setdefault(key, []).extend([v] * weight)
    out = {k: float(np.mean(v)) for k, v in totals.items()}
    out.update(counts)
    return out


def fit_model(items: Sequence[Item], *, l2: float = 1.0, provenance: dict[str, str | float | int] | None = None) -> ScoreModel:
    """Fits both parts and tau on all items."""
    m = _fit(items, l2)
    return ScoreModel(m.respond, m.respond_bias, m.address, m.tau, provenance or {})


def baselines(items: Sequence[Item]) -> dict[str, float]:
    """Reference points: similarity alone and most-recent-speaker alone on the addressee task."""
    sim_i, last_i = ADDRESS_FEATURES.index("sim"), ADDRESS_FEATURES.index("last_speaker")
    addr = [it for it in items if it.task == "addressee"]
    if not addr:
        return {}
    sim = np.mean([np.argmax(it.x[:, sim_i]) == np.argmax(it.y) for it in addr])
    last = np.mean([np.argmax(it.x[:, last_i]) == np.argmax(it.y) for it in addr])
    return {"similarity_only_accuracy": float(sim), "last_speaker_only_accuracy": float(last)}
