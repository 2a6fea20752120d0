"""Participation features and the calibrated score r_i = sigmoid(w . x_i + b).

Small local models asked for a score type 0.5 almost every time, and pick the addressee of a
two-candidate conversation at chance; a plain embedding similarity between the user's words and
each candidate's recent words picks it 74% of the time. So the score is a logistic combination of
explicit features (and, optionally, the model's token probability for its choice), with weights
and the threshold tau fitted on the dev data by ``m2hri eval coordination --fit``.
"""

from __future__ import annotations

import math
import re
import threading
import tomllib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from m2hri_edge.backends.base import Embedder

# Turn-level: are the robots being spoken to at all? (fitted on respond-or-silent data)
RESPOND_FEATURES = (
    "any_named",  # some robot's name was heard
    "robot_spoke_last",  # the line before the user's was a robot's
    "max_sim",  # best similarity of the utterance to any robot's recent lines
    "question",  # the utterance asks something
    "second_person",  # the utterance says "you"
    "any_facing",  # the user faces one of the robots
    "llm_respond",  # the chat model's probability that somebody answers, minus 0.5
    "robot_recency",  # 1 / lines since a robot last spoke (1: it said the last line); 0 when none has
    "other_human_last",  # the line before was another person's (two people talking with each other)
    "answers_human",  # ... and that line asked a question: this turn likely answers it
    "same_speaker_last",  # the speaker goes on from their own previous line
    "robot_mentioned",  # a robot's name is heard, but not as a vocative ("does Nova know?")
    "third_person_robot",  # the robot is talked about: "the robot", "can it / she / he"
    "human_sim_margin",  # similarity to the other person's last line minus to the robots' last lines
    "acknowledgement",  # a short "ok", "yes", "thanks" that closes an exchange
    "joint_proposal",  # "let's", "we could", "shall we": people planning together
    "hedge",  # "I think", "maybe", "I don't know": answering or musing rather than asking a robot
    "request",  # "please", "can you", "could you", "I'd like": asking for service
    "info_question",  # "where", "what time", "how do / many": the questions a robot is there for
    "tag_question",  # "do you know", "right?", "isn't it?": checking with the other person
)
# Per agent: which robot is it for? (fitted on the addressee data)
ADDRESS_FEATURES = (
    "named",  # this agent's name was heard
    "other_named",  # another agent's name was heard and this one's was not
    "last_speaker",  # this agent spoke last among the robots
    "sim",  # max cosine similarity of the utterance to this agent's recent lines
    "sim_margin",  # sim minus the best other agent's sim
    "facing",  # +1 the user faces this robot, -1 faces another one, 0 unknown
    "volunteer",  # personality prior for speaking up: (extraversion - 3) / 2
    "llm_share",  # the chat model's probability for this agent, minus chance
    "sim_last",  # cosine of the utterance to this agent's most recent line
    "recency",  # 1 / lines since this agent last spoke (1: the last line); 0 when it has not
    "asked_question",  # this agent's most recent line asked something
    "spoke_since_user",  # this agent spoke after the speaker's own previous line (it replied to them)
    "mentions_user",  # this agent's recent lines name the speaker
    "user_mentioned",  # the speaker's recent lines named this agent
    "overlap",  # share of the utterance's content words found in this agent's recent lines
    "addressee",  # the trained addressee model's cosine of the utterance to this agent's last lines
    "addressee_margin",  # addressee minus the best other agent's
)
FEATURES = RESPOND_FEATURES + ADDRESS_FEATURES
# the address features the trained addressee model computes (0 without it)
MODEL_FEATURES = ("addressee", "addressee_margin")

_QUESTION = re.compile(
    r"\?|^(what|why|how|who|where|when|which|can|could|would|will|do|does|did|is|are|should|tell)\b", re.I
)
_YOU = re.compile(r"\b(you|your|yours|yourself|u)\b", re.I)
_THIRD_PERSON_ROBOT = re.compile(
    r"\b(the robot|this robot|that robot|(can|could|does|did|"
    r"will|would|is|knows?) (it|she|he)\b|ask (it|her|him)\b)",
    re.I,
)
_ACK = re.compile(
    r"^\W*(ok(ay)?|yes|yeah|yep|no|right|sure|fine|great|good|perfect|thanks?( you)?|oh|ah|alright|"
    r"all right|that's (nice|great|good|a shame)|well)\b[\w\s,'!.]{0,24}$",
    re.I,
)
_JOINT = re.compile(
    r"\b(let's|let us|we'll|we will|we could|we can go|shall we|we should|we're going to|we are going to)\b",
    re.I,
)
_HEDGE = re.compile(
    r"\b(i think|i guess|maybe|perhaps|probably|i don't know|i do not know|normally|i'm not sure)\b", re.I
)
_REQUEST = re.compile(
    r"\b(please|can you|could you|would you|will you|tell me|i'd like|i would like|i want)\b", re.I
)
_INFO = re.compile(
    r"\b(where|what time|when|how (do|can|many|much|long|far)|which (floor|room|way|door)|what's on|"
    r"is there|are there)\b",
    re.I,
)
_TAG = re.compile(
    r"\b(do you know|don't you|didn't you|right\s*\?|isn't it|aren't we|wasn't it|no\s*\?)", re.I
)
_TOKEN = re.compile(r"[a-z0-9']+")
_STOP = frozenset(
    "a an the and or but if of to in on at for with from by "
    "as is are was were be been am i you he she it we they "
    "me him her us them my your his its our their this that "
    "these those there here what which who how why when "
    "where do does did not no yes so just can could would will should have has had 's 't 'm 're 'll 've n't "
    "ok okay oh um uh yeah".split()
)


def is_question(text: str) -> bool:
    """A question mark or an interrogative first word."""
    return bool(_QUESTION.search(text.strip()))


def content_words(text: str) -> set[str]:
    """Lower-cased tokens minus function words: what lexical overlap compares."""
    return {w for w in _TOKEN.findall(text.lower()) if w not in _STOP and len(w) > 1}


def mentions(text: str, name: str) -> bool:
    """Whether ``name`` occurs as a whole word in ``text`` (case and punctuation ignored)."""
    key = re.sub(r"[^a-z0-9]", "", name.lower())
    return bool(key) and key in {re.sub(r"[^a-z0-9]", "", w) for w in _TOKEN.findall(text.lower())}


def turn_features(text: str) -> dict[str, float]:
    """Features of the utterance itself, the same for every agent."""
    return {
        "question": float(is_question(text)),
        "second_person": float(bool(_YOU.search(text))),
        "third_person_robot": float(bool(_THIRD_PERSON_ROBOT.search(text))),
        "acknowledgement": float(bool(_ACK.match(text.strip())) and len(text) <= 40),
        "joint_proposal": float(bool(_JOINT.search(text))),
        "hedge": float(bool(_HEDGE.search(text))),
        "request": float(bool(_REQUEST.search(text))),
        "info_question": float(bool(_INFO.search(text))),
        "tag_question": float(bool(_TAG.search(text))),
    }


class SimilarityCache:
    """Embeds utterances once; the same lines come back turn after turn."""

    def __init__(self, embedder: Embedder, capacity: int = 512) -> None:
        self.embedder = embedder
        self.capacity = capacity
        self._cache: dict[str, np.ndarray] = {}
        # the session embeds lines in the background as they are said (Coordinator.heard) while decide reads
        self._lock = threading.Lock()

    def vectors(self, texts: Sequence[str]) -> np.ndarray:
        """(len(texts), dim) unit vectors; the ones not cached are embedded in one batch."""
        if not texts:
            return np.zeros((0, self.embedder.dim), dtype=np.float32)
        with self._lock:
            found = {t: self._cache[t] for t in texts if t in self._cache}
            missing = [t for t in dict.fromkeys(texts) if t not in found]
            if missing:
                for t, v in zip(missing, self.embedder.embed(missing), strict=True):
                    found[t] = v
                    if len(self._cache) >= self.capacity:
                        self._cache.pop(next(iter(self._cache)))
                    self._cache[t] = v
            # read from ``found``: a batch larger than the capacity evicts some of its own texts
            return np.stack([found[t] for t in texts])

    def max_similarity(self, text: str, lines: Sequence[str]) -> float:
        """Max cosine between ``text`` and any of ``lines`` (0 when there are none)."""
        if not lines:
            return 0.0
        vecs = self.vectors([text, *lines])
        return float(np.max(vecs[1:] @ vecs[0]))


def _logit(p: float) -> float:
    return math.log(p / (1.0 - p))


def _sigmoid(z: float) -> float:
    return 1.0 / (1.0 + math.exp(-max(-60.0, min(60.0, z))))


@dataclass(frozen=True)
class ScoreModel:
    """Two fitted logistic parts and the threshold tau.

    r_i = P(the robots are addressed | turn) * share_i / max_j share_j, where share is a softmax
    of the per-agent address logits. The most likely addressee gets the full respond probability;
    another robot only gets near it when the evidence for both is close.
    """

    respond: Mapping[str, float]
    respond_bias: float
    address: Mapping[str, float]
    tau: float
    provenance: Mapping[str, str | float | int] = field(default_factory=dict)
    # a second robot answers a turn nobody was named in only when its share is at least this
    # fraction of the best one's: the dev data has no implicit turn meant for both, so 1.0 (ties)
    pair_ratio: float = 1.0
    # share of the fitting data's turns that were meant for the robot (0: not recorded); the
    # respond bias carries it, so a setting with a different share shifts it (see with_addressed_share)
    addressed_share: float = 0.0

    def with_addressed_share(self, share: float) -> ScoreModel:
        """The model for a setting where ``share`` of the user's turns are meant for the robots.

        A logistic model's bias holds the log-odds of its training base rate; moving to another base
        rate adds logit(share) - logit(fitted share) to it (prior shift). The hospital dialogues the
        respond part is fitted on have two people talking to each other as well as to the robot; with
        one user and two robots nearly every turn is for the robots.
        """
        if not 0.0 < share < 1.0:
            raise ValueError(f"addressed_share must be strictly between 0 and 1, got {share}")
        if not 0.0 < self.addressed_share < 1.0:
            raise ValueError(
                "the weights file records no addressed_share for its fitting data; refit it with "
                "`m2hri eval coordination --fit`"
            )
        shift = _logit(share) - _logit(self.addressed_share)
        return replace(self, respond_bias=self.respond_bias + shift)

    def p_respond(self, features: Mapping[str, float]) -> float:
        return _sigmoid(self.respond_bias + sum(self.respond.get(k, 0.0) * v for k, v in features.items()))

    def shares(self, per_agent: Mapping[str, Mapping[str, float]]) -> dict[str, float]:
        logits = {a: sum(self.address.get(k, 0.0) * v for k, v in f.items()) for a, f in per_agent.items()}
        top = max(logits.values(), default=0.0)
        exp = {a: math.exp(z - top) for a, z in logits.items()}
        total = sum(exp.values()) or 1.0
        return {a: e / total for a, e in exp.items()}

    def select(self, scores: Mapping[str, float], cap: int) -> list[str]:
        """Agents whose r_i reaches tau, best first; after the best, only those within pair_ratio of it."""
        ranked = sorted(scores.items(), key=lambda kv: -kv[1])
        if not ranked or ranked[0][1] < self.tau:
            return []
        floor = max(self.tau, self.pair_ratio * ranked[0][1])
        return [ranked[0][0], *(a for a, r in ranked[1:] if r >= floor)][:cap]

    def scores(
        self, turn: Mapping[str, float], per_agent: Mapping[str, Mapping[str, float]]
    ) -> dict[str, float]:
        """r_i for every agent."""
        p = self.p_respond(turn)
        shares = self.shares(per_agent)
        best = max(shares.values(), default=1.0) or 1.0
        return {a: p * s / best for a, s in shares.items()}

    @property
    def uses_addressee(self) -> bool:
        """Whether the trained addressee model's features carry weight (the coordinator must load it)."""
        return any(abs(self.address.get(k, 0.0)) > 1e-9 for k in MODEL_FEATURES)

    @property
    def uses_llm(self) -> bool:
        return (
            abs(self.respond.get("llm_respond", 0.0)) > 1e-9 or abs(self.address.get("llm_share", 0.0)) > 1e-9
        )

    @classmethod
    def load(cls, path: str | Path) -> ScoreModel:
        """Reads a weights file written by ``m2hri eval coordination --fit``."""
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
            model = data["model"]
            respond = {str(k): float(v) for k, v in model["respond"].items()}
            address = {str(k): float(v) for k, v in model["address"].items()}
            for part, known in ((respond, RESPOND_FEATURES), (address, ADDRESS_FEATURES)):
                unknown = sorted(set(part) - set(known))
                if unknown:
                    raise ValueError(f"unknown feature {unknown[0]!r}; features are {', '.join(known)}")
            tau = float(model["tau"])
            if not 0.0 <= tau <= 1.0:
                raise ValueError(f"tau must be in 0..1, got {tau}")
            pair_ratio = float(model.get("pair_ratio", 1.0))
            if not 0.0 <= pair_ratio <= 1.0:
                raise ValueError(f"pair_ratio must be in 0..1, got {pair_ratio}")
            share = float(model.get("addressed_share", 0.0))
            if not 0.0 <= share < 1.0:
                raise ValueError(f"addressed_share must be in 0..1, got {share}")
            return cls(respond, float(model["respond_bias"]), address, tau, dict(data.get("provenance", {})),
                       pair_ratio, share)
        except FileNotFoundError:
            raise ValueError(f"{path}: no such coordinator weights file") from None
        except KeyError as exc:
            raise ValueError(f"{path}: not a coordinator weights file: no key {exc} (needs [model] with tau, "
                             "respond_bias, [model.respond] and [model.address])") from None
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"{path}: not a coordinator weights file: not TOML ({exc})") from None
        except (OSError, TypeError, ValueError, AttributeError) as exc:
            raise ValueError(f"{path}: not a coordinator weights file: {exc}") from None

    def save(self, path: str | Path, header: str = "") -> None:
        lines = [f"# {h}" for h in header.splitlines()] if header else []
        lines += ["[model]", f"tau = {self.tau:.4f}", f"pair_ratio = {self.pair_ratio:.4f}",
                  f"respond_bias = {self.respond_bias:.6f}", f"addressed_share = {self.addressed_share:.4f}",
                  "", "[model.respond]"]
        lines += [f"{k} = {self.respond.get(k, 0.0):.6f}" for k in RESPOND_FEATURES]
        lines += ["", "[model.address]"]
        lines += [f"{k} = {self.address.get(k, 0.0):.6f}" for k in ADDRESS_FEATURES]
        lines += ["", "[provenance]"]
        for k, v in self.provenance.items():
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                lines.append(f'{k} = "{v}"')
            else:  # numpy scalars are ints / floats too, but their repr is not TOML
                lines.append(f"{k} = {int(v) if isinstance(v, int) else float(v)!r}")
        Path(path).write_text("\n".join(lines) + "\n", encoding="utf-8")


def fit_logistic(
    x: np.ndarray, y: np.ndarray, *, l2: float = 1.0, iters: int = 50, intercept: bool = True
) -> tuple[np.ndarray, float]:
    """L2-regularized logistic regression by Newton's method (no intercept penalty)."""
    n, d = x.shape
    xb = np.hstack([x, np.ones((n, 1)) if intercept else np.zeros((n, 1))])
    w = np.zeros(d + 1)
    reg = np.full(d + 1, l2)
    reg[-1] = 0.0
    for _ in range(iters):
        p = 1.0 / (1.0 + np.exp(-np.clip(xb @ w, -60, 60)))
        grad = xb.T @ (p - y) + reg * w
        hess = (xb * (p * (1 - p))[:, None]).T @ xb + np.diag(reg) + 1e-9 * np.eye(d + 1)
        step = np.linalg.solve(hess, grad)
        w -= step
        if np.max(np.abs(step)) < 1e-8:
            break
    return w[:-1], float(w[-1])
