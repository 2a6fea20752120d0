"""Fits and measures the coordinator on external dev data (``../shared/eval/coordination``).

Three tasks, each mapped onto robots and judged through :meth:`Coordinator.decide` itself:
- two-way addressee (Ubuntu IRC, two candidates): the two candidates play the two robots, the
  context is the conversation so far, the item's text is the user's turn. Outcome: the right robot
  only, both (an overlap), neither, or the wrong one.
- IRC reply links (2-11 candidates, every candidate a robot): accuracy separately for turns that
  name their addressee and turns that do not.
- hospital dialogues (two people and the robot ARI): ARI is the one agent; a person's turn addressed
  to ARI needs an answer, a turn between the people needs silence. Swept over tau.

Features come from :meth:`Coordinator.features`, the code the live system runs. The respond part
is fitted on the hospital turns, the address part (a conditional logit over the candidates) on the
two addressee sets, and tau on the hospital turns. Every reported figure is out of fold: folds are
whole dialogues / conversations (the two-way set is one long conversation, so contiguous blocks),
and each fold is judged by a model and a tau fitted on the other folds only.
"""

from __future__ import annotations

import re
import sys
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from m2hri_edge.backends.base import ChatBackend, Embedder
from m2hri_edge.config import CoordinatorConfig
from m2hri_edge.coordination.addressee_data import strip_names
from m2hri_edge.coordination.addressee_model import AddresseeModel
from m2hri_edge.coordination.addressing import find_addressing
from m2hri_edge.coordination.coordinator import _ANYONE, Candidate, Coordinator, LLMProbeError, llm_probe
from m2hri_edge.coordination.scoring import (
    ADDRESS_FEATURES,
    RESPOND_FEATURES,
    ScoreModel,
    SimilarityCache,
    fit_logistic,
)
from m2hri_edge.datafiles import DataFileError, numbered_jsonl
from m2hri_edge.types import Decision, Observation, Utterance
from m2hri_edge.working_memory import WorkingMemory

# Address features whose dev-data signal is an artefact: the two-way corpus had leading name
# mentions removed (a few replies even start with the *other* candidate's name), so a fitted weight
# for names would be negative. At run time the rule layer decides named turns; these get priors.
NOT_FITTED = ("named", "other_named")
# priors for cues the dev data does not contain (nobody in it faces a robot or has a personality),
# and for names (NOT_FITTED)
PRIORS = {"facing": 1.0, "volunteer": 0.5, "named": 2.0, "other_named": -2.0}
FOLDS = 5
TASKS = ("two_way", "irc", "hospital")
TAU_GRID = tuple(round(t, 2) for t in np.arange(0.30, 0.96, 0.05))

_HOSPITAL_LINE = re.compile(r"^(\d+)\s+(\w+)->([\w+]+):\s*(.*?)\s*@.*\$\s*$")
_ROBOT = "ARI"

Progress = Callable[[str, int, int], None]


@dataclass(frozen=True)
class Case:
    """One user turn of the dev data, as the live system would see it."""

    task: str  # one of TASKS
    group: str  # the dialogue / conversation it comes from (folds never split one)
    speaker: str
    text: str
    agents: tuple[str, ...]  # the robots the candidates are mapped onto
    context: tuple[tuple[str, str], ...]  # (speaker, text) so far, oldest first
    targets: tuple[str, ...]  # who should answer; () = nobody
    explicit: bool = False  # the text names its addressee (IRC items)


@dataclass(frozen=True)
class Item:
    """A case's features: the turn row, one row per agent, and the index of the addressee."""

    case: Case
    turn_x: np.ndarray  # (n_respond_features,)
    x: np.ndarray  # (n_agents, n_address_features)
    target: int  # index into case.agents, -1 for nobody


# the file of each task inside an eval/coordination folder
STANDARD_FILES = {"two_way": "addressee_2way_dev.jsonl", "irc": "addressee_irc_dev.jsonl",
                  "hospital": "hri_hospital_dev"}
_ITEM_KEYS = ("context", "speaker", "text", "candidates", "addressee")


def _addressee_case(task: str, row: dict, where: str) -> Case:
    try:
        candidates = tuple(map(str, row["candidates"]))
        context = tuple((str(c["speaker"]), str(c["text"])) for c in row["context"])
        case = Case(task, "", str(row["speaker"]), str(row["text"]), candidates, context,
                    (str(row["addressee"]),), bool(row.get("explicit", False)))
    except (KeyError, TypeError) as exc:
        raise DataFileError(f"{where}: item {row.get('id', '?')!r}: context turns need speaker and text "
                            f"({type(exc).__name__} {exc})") from None
    if case.targets[0] not in candidates:
        raise DataFileError(f"{where}: addressee {case.targets[0]!r} is not among the candidates "
                            f"{list(candidates)}")
    if task == "two_way" and len(candidates) != 2:
        raise DataFileError(f"{where}: a two-way item has two candidates, this one {len(candidates)} "
                            "(an IRC reply-link file? give it with --irc)")
    return case


def _addressee_cases(task: str, path: Path, limit: int | None) -> list[Case]:
    rows = numbered_jsonl(path, "addressee item", required=_ITEM_KEYS)[:limit]
    if not rows:
        raise DataFileError(f"{path}: no addressee items")
    cases = [_addressee_case(task, row, f"{path}: line {n}") for n, row in rows]
    if task == "two_way":
        # one long conversation: contiguous blocks keep neighbouring items (shared context) together
        return [replace(c, group=f"block{i * FOLDS // len(cases)}") for i, c in enumerate(cases)]
    return [replace(c, group=str(row.get("id", "")).split(":")[0])
            for c, (_, row) in zip(cases, rows, strict=True)]


def load_sets(paths: Mapping[str, Path], *, limit: int | None = None) -> list[Case]:
    """Reads the given sets: ``paths`` maps a task of TASKS to its file (hospital: a folder or one dialogue).

    ``limit`` caps each task, taken from the start of each file.

    Raises:
        DataFileError: a file is missing or not in its task's format (named with its line).
    """
    cases: list[Case] = []
    for task in TASKS:
        if task in paths:
            path = Path(paths[task])
            cases += (_hospital_cases(path, limit) if task == "hospital"
                      else _addressee_cases(task, path, limit))
    return cases


def load_cases(data: Path, *, limit: int | None = None, tasks: Iterable[str] = TASKS) -> list[Case]:
    """Reads the dev sets of an eval/coordination folder under their standard names (STANDARD_FILES)."""
    return load_sets({t: Path(data) / STANDARD_FILES[t] for t in tasks}, limit=limit)


def _hospital_lines(dialogue: Path) -> list[tuple[str, list[str], str]]:
    """(speaker, addressees, text) of each line of one dialogue file."""
    try:
        raw_lines = dialogue.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError) as exc:
        raise DataFileError(f"{dialogue}: unreadable as UTF-8 text ({exc})") from None
    lines = []
    for raw in raw_lines:
        m = _HOSPITAL_LINE.match(raw.strip())
        if m:
            lines.append((m.group(2), m.group(3).split("+"), m.group(4)))
    if not lines:
        raise DataFileError(f"{dialogue}: no line reads 'NN Speaker->Addressee: text @annotation$' "
                            "(not a hospital dialogue)")
    return lines


def _hospital_cases(path: Path, limit: int | None) -> list[Case]:
    if path.is_dir():
        files = sorted(path.glob("*.txt"))
        if not files:
            raise DataFileError(f"{path}: no dialogue .txt files in this folder")
    elif path.is_file():
        files = [path]
    else:
        raise DataFileError(f"{path}: no such hospital dialogue file or folder")
    cases: list[Case] = []
    for dialogue in files:
        lines = _hospital_lines(dialogue)
        for i, (speaker, addressees, text) in enumerate(lines):
            if speaker == _ROBOT:
                continue
            if limit is not None and len(cases) >= limit:
                return cases
            context = tuple((s, t) for s, _, t in lines[max(0, i - 8):i])
            cases.append(Case("hospital", dialogue.stem, speaker, text, (_ROBOT,), context,
                              (_ROBOT,) if _ROBOT in addressees else ()))
    return cases


def _inputs(case: Case) -> tuple[list[Candidate], WorkingMemory]:
    """The case as decide() takes it: robots observing the speaker, and the window so far."""
    cands = [Candidate(a, (), Observation(a, len(case.context), case.speaker, case.text), 0.0)
             for a in case.agents]
    wm = WorkingMemory(k=len(case.context) + 1)
    for i, (speaker, text) in enumerate(case.context):
        wm.add(Utterance(speaker, text, i))
    return cands, wm


def featurize(coordinator: Coordinator, case: Case, chat: ChatBackend | None = None) -> Item:
    """x_t and x_i exactly as decide() computes them (plus the model probe when ``chat`` is given)."""
    cands, wm = _inputs(case)
    addressing = find_addressing(case.text, {a: (a,) for a in case.agents},
                                 coordinator.cfg.name_match_threshold)
    turn_x, feats = coordinator.features(case.text, cands, wm, addressing)
    if chat is not None:
        try:
            probs = llm_probe(chat, case.text, list(case.agents), wm.lines())
            turn_x["llm_respond"] = probs[_ANYONE] - 0.5
            for a in case.agents:
                feats[a]["llm_share"] = probs[a] - 1.0 / len(case.agents)
        except LLMProbeError:
            pass
    tx = np.array([turn_x[f] for f in RESPOND_FEATURES], dtype=np.float64)
    x = np.array([[feats[a][f] for f in ADDRESS_FEATURES] for a in case.agents], dtype=np.float64)
    target = case.agents.index(case.targets[0]) if case.targets else -1
    return Item(case, tx, x, target)


def make_coordinator(embedder: Embedder | SimilarityCache, model: ScoreModel | None = None,
                     chat: ChatBackend | None = None, addressee: AddresseeModel | None = None,
                     cfg: CoordinatorConfig | None = None) -> Coordinator:
    """A coordinator (default config, outcomes on) whose embeddings are cached across calls."""
    cache = embedder if isinstance(embedder, SimilarityCache) else SimilarityCache(embedder, capacity=200_000)
    return Coordinator(cfg or CoordinatorConfig(outcomes=True), model or ScoreModel({}, 0.0, {}, 0.5), cache,
                       chat, addressee=addressee)


def featurize_all(coordinator: Coordinator, cases: Sequence[Case], *, chat: ChatBackend | None = None,
                  progress: Progress | None = None, batch: int = 256) -> list[Item]:
    """Embeds every distinct line once, in batches, then computes each case's features."""
    texts = list(dict.fromkeys(t for c in cases for t in (c.text, *(x for _, x in c.context))))
    for start in range(0, len(texts), batch):
        coordinator.similarity.vectors(texts[start:start + batch])
        if progress:
            progress("embedding", min(start + batch, len(texts)), len(texts))
    if coordinator.addressee is not None:
        lines = list(dict.fromkeys(x for c in cases for _, x in c.context))
        replies = [strip_names(c.text, c.agents) or c.text for c in cases]
        for start in range(0, len(lines) + len(replies), batch):
            coordinator.addressee.warm((lines + replies)[start:start + batch], batch=batch)
            if progress:
                progress("addressee model", min(start + batch, len(lines) + len(replies)),
                         len(lines) + len(replies))
    items = []
    for n, case in enumerate(cases, start=1):
        items.append(featurize(coordinator, case, chat))
        if progress and (n % 200 == 0 or n == len(cases)):
            progress("features", n, len(cases))
    return items


def fit_conditional_logit(groups: Sequence[np.ndarray], targets: Sequence[int], *, l2: float = 1.0,
                          weights: Sequence[float] | None = None, iters: int = 50) -> np.ndarray:
    """Weights w of P(candidate j) = softmax_j(w . x_j), by Newton's method with an L2 penalty.

    ``weights`` scales each group's log-likelihood (1 each when not given).
    """
    d = groups[0].shape[1]
    weights = [1.0] * len(groups) if weights is None else weights
    w = np.zeros(d)
    for _ in range(iters):
        grad = l2 * w
        hess = (l2 + 1e-9) * np.eye(d)
        for x, t, weight in zip(groups, targets, weights, strict=True):
            z = x @ w
            p = np.exp(z - z.max())
            p /= p.sum()
            mean = p @ x
            grad += weight * (mean - x[t])
            hess += weight * ((x * p[:, None]).T @ x - np.outer(mean, mean))
        step = np.linalg.solve(hess, grad)
        w -= step
        if np.max(np.abs(step)) < 1e-8:
            break
    return w


def fit(items: Sequence[Item], *, l2: float = 1.0, priors: dict[str, float] | None = None,
        drop: Sequence[str] = (), grid: Sequence[float] | None = None) -> ScoreModel:
    """Respond part and tau on the hospital turns, address part on the addressee items.

    The name columns are blanked before fitting (NOT_FITTED): on the IRC set the weights would mostly
    learn the name, which the rule layer decides at run time; names get ``priors`` instead.
    """
    resp = [it for it in items if it.case.task == "hospital"]
    addr = [it for it in items if it.case.task != "hospital" and it.target >= 0]
    respond, bias = {}, 0.0
    if resp:
        w, bias = fit_logistic(np.vstack([it.turn_x for it in resp]),
                               np.array([float(it.target >= 0) for it in resp]), l2=l2)
        respond = dict(zip(RESPOND_FEATURES, map(float, w), strict=True))
    address: dict[str, float] = {}
    if addr:
        masked = [it.x.copy() for it in addr]
        for x in masked:
            for name in (*NOT_FITTED, *drop):
                x[:, ADDRESS_FEATURES.index(name)] = 0.0
        w, two_way_share = _balanced_address_fit(addr, masked, l2, (0.5,) if grid is None else grid)
        address = dict(zip(ADDRESS_FEATURES, map(float, w), strict=True))
    address.update({k: v for k, v in (priors or {}).items() if k not in drop})
    share = float(np.mean([it.target >= 0 for it in resp])) if resp else 0.0
    model = ScoreModel(respond, bias, address, 0.5, addressed_share=share,
                       provenance={"two_way_share": two_way_share} if addr else {})
    return replace(model, tau=choose_tau(resp, model))


# shares of the address part's loss given to the two-way set that `--balance minimax` tries (the default,
# grid None, is 0.5: each set weighs the same)
BALANCE_GRID = (0.5, 0.65, 0.8, 0.9, 0.97)


def _ranking_credit(xs: Sequence[np.ndarray], targets: Sequence[int], w: np.ndarray) -> float:
    """Mean credit of the top score x . w (1/k when the target is among k tied at the top)."""
    credit = 0.0
    for x, t in zip(xs, targets, strict=True):
        z = x @ w
        top = np.flatnonzero(np.isclose(z, z.max()))
        credit += 1.0 / len(top) if t in top else 0.0
    return credit / max(1, len(xs))


def _best_single(xs: Sequence[np.ndarray], targets: Sequence[int]) -> float:
    """The best credit any one feature column reaches alone, in either direction."""
    best = 0.0
    for j in range(xs[0].shape[1]):
        if any(np.ptp(x[:, j]) > 0 for x in xs):
            unit = np.eye(xs[0].shape[1])[j]
            best = max(best, _ranking_credit(xs, targets, unit), _ranking_credit(xs, targets, -unit))
    return best


def _balanced_address_fit(addr: Sequence[Item], masked: Sequence[np.ndarray], l2: float,
                          grid: Sequence[float]) -> tuple[np.ndarray, float]:
    """The address weights whose ranking beats the best single feature by the widest margin on its
    weakest set (two-way, IRC implicit), over a grid of how much the two-way set counts.

    The two-way set is built so that recency is worthless; in natural IRC it is informative. Weighted
    equally, the fit kept a recency weight that made it worse than similarity alone on two-way.
    """
    targets = [it.target for it in addr]
    sets = {"two_way": [i for i, it in enumerate(addr) if it.case.task == "two_way"],
            "irc_implicit": [i for i, it in enumerate(addr)
                             if it.case.task == "irc" and not it.case.explicit]}
    sets = {k: v for k, v in sets.items() if v}
    n_two = sum(it.case.task == "two_way" for it in addr)
    grid = tuple(grid) if 0 < n_two < len(addr) else (n_two / max(1, len(addr)),)
    singles = {k: _best_single([masked[i] for i in v], [targets[i] for i in v]) for k, v in sets.items()}
    best: tuple[float, np.ndarray, float] | None = None
    for share in grid:
        weights = [len(addr) * (share / n_two if it.case.task == "two_way"
                                else (1 - share) / (len(addr) - n_two))
                   for it in addr] if 0 < n_two < len(addr) else None
        w = fit_conditional_logit(masked, targets, l2=l2, weights=weights)
        margin = min((_ranking_credit([masked[i] for i in v], [targets[i] for i in v], w) - singles[k]
                      for k, v in sets.items()), default=0.0)
        if best is None or margin > best[0] + 1e-9:
            best = (margin, w, share)
    assert best is not None
    return best[1], best[2]


def _p_respond(it: Item, model: ScoreModel) -> float:
    return model.p_respond(dict(zip(RESPOND_FEATURES, it.turn_x, strict=True)))


def choose_tau(resp: Sequence[Item], model: ScoreModel, *, min_recall: float = 0.9) -> float:
    """The tau with the best silence F1 among those that still answer ``min_recall`` of the turns.

    Answer recall is the issue's first constraint (a robot ignoring the user is the worse failure);
    within it, silence F1 weighs silence precision against the interruptions avoided. A rule on
    precision alone picks a tau where the robot is almost never silent.
    """
    if not resp:
        return 0.5
    scores = np.array([_p_respond(it, model) for it in resp])
    truth = np.array([it.target >= 0 for it in resp])
    best, best_tau = (False, -1.0), 0.5
    for tau in np.unique(np.round(scores, 3)):
        m = respond_measures(scores >= tau, truth)
        key = (m["answer_recall"] >= min_recall, m["silence_f1"])
        if key > best:
            best, best_tau = key, float(tau)
    return best_tau


def respond_measures(answered: np.ndarray, addressed: np.ndarray) -> dict[str, float]:
    """Answer recall / precision / F1, silence precision / recall and the interruption rate."""
    answered, addressed = np.asarray(answered, dtype=bool), np.asarray(addressed, dtype=bool)
    tp = float((answered & addressed).sum())
    silent_right = float((~answered & ~addressed).sum())
    recall = tp / max(1.0, float(addressed.sum()))
    precision = tp / max(1.0, float(answered.sum()))
    return {
        "answer_recall": recall,
        "answer_precision": precision,
        "answer_f1": 2 * precision * recall / (precision + recall) if precision + recall else 0.0,
        "silence_precision": silent_right / max(1.0, float((~answered).sum())),
        "silence_recall": silent_right / max(1.0, float((~addressed).sum())),
        "silence_f1": 2 * silent_right / max(1.0, float((~answered).sum() + (~addressed).sum())),
        # the robot speaking into a turn the people addressed to each other
        "interruption_rate": float((answered & ~addressed).sum()) / max(1.0, float((~addressed).sum())),
        "n": float(len(addressed)),
    }


def _outcome(decision: Decision, case: Case) -> str:
    selected = set(decision.selected)
    if not selected:
        return "neither"
    if selected == set(case.targets):
        return "right_only"
    if set(case.targets) <= selected:
        return "overlap"
    return "wrong"


def fold_of(cases: Sequence[Case]) -> list[int]:
    """Fold index of each case: whole groups, dealt round-robin within each task."""
    order: dict[tuple[str, str], int] = {}
    for c in cases:
        key = (c.task, c.group)
        if key not in order:
            order[key] = sum(1 for t, _ in order if t == c.task)
    return [order[(c.task, c.group)] % FOLDS for c in cases]


@dataclass
class Predictions:
    """Out-of-fold outcomes of every case through decide(), and the hospital sweep."""

    outcomes: list[str]  # per case, at the tau fitted on the other folds
    picks: list[int]  # per case, the agent with the highest score (-1 when there are none)
    labels: list[str]  # per case, Decision.outcome (answer / silent / wait / unclear / to_group)
    standby: list[str]  # per case, the robot that waits or checks ("" when none)
    answered_at: dict[float, list[bool]]  # hospital: tau -> answered, per hospital case in order
    taus: list[float]  # the tau of each fold


def cross_validate(items: Sequence[Item], coordinator: Coordinator, *, l2: float = 1.0,
                   priors: dict[str, float] | None = None, progress: Progress | None = None,
                   drop: Sequence[str] = (), fixed: ScoreModel | None = None,
                   grid: Sequence[float] | None = None) -> Predictions:
    """Each case is decided by a coordinator whose model and tau were fitted without its fold.

    ``drop`` leaves address features out of the fit (the coordinator without the trained model);
    ``fixed`` decides every fold with that model instead (the shipped weights, nothing fitted)."""
    folds = fold_of([it.case for it in items])
    outcomes = [""] * len(items)
    labels = [""] * len(items)
    standby = [""] * len(items)
    picks = [-1] * len(items)
    hospital = [i for i, it in enumerate(items) if it.case.task == "hospital"]
    answered_at = {tau: [False] * len(hospital) for tau in TAU_GRID}
    taus = []
    done = 0
    for k in range(FOLDS):
        model = fixed or fit([it for it, f in zip(items, folds, strict=True) if f != k], l2=l2, priors=priors,
                             drop=drop, grid=grid)
        taus.append(model.tau)
        coordinator.model = model
        for i, (it, f) in enumerate(zip(items, folds, strict=True)):
            if f != k:
                continue
            cands, wm = _inputs(it.case)
            decision = coordinator.decide(len(it.case.context), it.case.text, cands, wm)
            outcomes[i] = _outcome(decision, it.case)
            labels[i] = decision.outcome
            standby[i] = decision.standby[0] if decision.standby else ""
            picks[i] = (it.case.agents.index(max(decision.scores, key=lambda s: s.score).agent)
                        if decision.scores else -1)
            done += 1
            if progress and done % 200 == 0:
                progress("deciding", done, len(items))
        for tau in TAU_GRID:
            coordinator.model = replace(model, tau=tau)
            for j, i in enumerate(hospital):
                if folds[i] == k:
                    cands, wm = _inputs(items[i].case)
                    answered_at[tau][j] = bool(coordinator.decide(0, items[i].case.text, cands, wm).selected)
    if progress:
        progress("deciding", len(items), len(items))
    return Predictions(outcomes, picks, labels, standby, answered_at, taus)


def _shares(outcomes: Sequence[str]) -> dict[str, float]:
    n = max(1, len(outcomes))
    return {k: sum(o == k for o in outcomes) / n for k in ("right_only", "overlap", "neither", "wrong")} | {
        "n": len(outcomes)}


def _last_speaker_pick(case: Case) -> int:
    """The most-recent-speaker rule: the candidate who spoke last (the first one if none did)."""
    for speaker, _ in reversed(case.context):
        if speaker in case.agents:
            return case.agents.index(speaker)
    return 0


def _name_pick(case: Case) -> int | None:
    """The candidate named in the text, when exactly one is."""
    named = [i for i, a in enumerate(case.agents)
             if re.search(rf"(?<!\w){re.escape(a.lower())}(?!\w)", case.text.lower())]
    return named[0] if len(named) == 1 else None


def report(items: Sequence[Item], pred: Predictions, *, seed: int = 0) -> dict:
    """Issue 7's coordination measures beside the baselines, from out-of-fold predictions."""
    rng = np.random.default_rng(seed)
    out: dict = {}
    by_task = {t: [i for i, it in enumerate(items) if it.case.task == t] for t in TASKS}
    for task in ("two_way", "irc"):
        idx = by_task[task]
        if not idx:
            continue
        cases = [items[i].case for i in idx]
        truth = [items[i].target for i in idx]
        random_pick = [int(rng.integers(len(c.agents))) for c in cases]
        last_pick = [_last_speaker_pick(c) for c in cases]
        section = {
            "coordinator": _shares([pred.outcomes[i] for i in idx]),
            "top_score_accuracy": float(np.mean([pred.picks[i] == t
                                                 for i, t in zip(idx, truth, strict=True)])),
            "baselines": {
                "both_always_answer": {"right_only": 0.0, "overlap": 1.0},
                "random_robot": {
                    "right_only": float(np.mean([p == t for p, t in zip(random_pick, truth, strict=True)]))},
                "most_recent_speaker": {
                    "right_only": float(np.mean([p == t for p, t in zip(last_pick, truth, strict=True)]))},
            },
        }
        if task == "two_way":
            sim = ADDRESS_FEATURES.index("sim")
            section["baselines"]["similarity_only"] = {
                "right_only": float(np.mean([int(np.argmax(items[i].x[:, sim])) == items[i].target
                                             for i in idx]))}
        else:
            for kind, want in (("explicit", True), ("implicit", False)):
                sub = [k for k, c in enumerate(cases) if c.explicit == want]
                section[kind] = {
                    **_shares([pred.outcomes[idx[k]] for k in sub]),
                    "most_recent_speaker": (float(np.mean([last_pick[k] == truth[k] for k in sub]))
                                            if sub else 0.0),
                    "random_robot": float(np.mean([random_pick[k] == truth[k] for k in sub])) if sub else 0.0,
                }
            name_else_last = [p if (p := _name_pick(c)) is not None else lp
                              for c, lp in zip(cases, last_pick, strict=True)]
            section["baselines"]["name_else_most_recent"] = {
                "right_only": float(np.mean([p == t for p, t in zip(name_else_last, truth, strict=True)]))}
        out[task] = section
    idx = by_task["hospital"]
    if idx:
        truth = np.array([items[i].target >= 0 for i in idx])
        answered = np.array([pred.outcomes[i] != "neither" for i in idx])
        robot_last = np.array([bool(items[i].case.context) and items[i].case.context[-1][0] == _ROBOT
                               for i in idx])
        out["hospital"] = {
            "coordinator": (respond_measures(answered, truth)
                            | {"tau_per_fold": [round(t, 3) for t in pred.taus]}),
            "tau_sweep": [{"tau": tau, **respond_measures(np.array(pred.answered_at[tau]), truth)}
                          for tau in TAU_GRID],
            "baselines": {
                "always_answer": respond_measures(np.ones_like(truth), truth),
                "most_recent_speaker": respond_measures(robot_last, truth),
            },
        }
    return out


def stderr_progress(stage: str, done: int, total: int) -> None:
    """Progress on stderr, one line per step."""
    print(f"  {stage}: {done}/{total}", file=sys.stderr, flush=True)
