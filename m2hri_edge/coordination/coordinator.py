"""The central coordinator: for each user turn, who answers (possibly nobody), in what order.

Layers, cheapest first:
1. Rules. Direct address by name (fuzzy) decides without any model where it is unambiguous;
   "both of you" / "everyone" selects all robots.
2. The calibrated score r_i from features (and, when the fitted weights use it, the chat model's
   token probability for its choice), against tau, capped at top-K.
3. Fail closed. If the model call fails, times out or gives nothing parseable, only a robot named
   in the utterance answers; otherwise nobody.

``coordination = "none"`` replaces all of it with :class:`LocalDecider`: each agent decides alone,
from its own context, as in the paper's without-coordination condition.
"""

from __future__ import annotations

import concurrent.futures
import logging
import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import replace

from m2hri_edge.backends.base import BackendError, ChatBackend, ChatResult, Message
from m2hri_edge.config import CoordinatorConfig
from m2hri_edge.coordination.addressee_model import AddresseeModel
from m2hri_edge.coordination.addressing import Addressing, find_addressing
from m2hri_edge.coordination.base import Candidate as Candidate  # the contract's type, also importable here
from m2hri_edge.coordination.scoring import (
    ScoreModel,
    SimilarityCache,
    content_words,
    is_question,
    mentions,
    turn_features,
)
from m2hri_edge.types import AgentScore, Decision, Utterance
from m2hri_edge.working_memory import WorkingMemory

log = logging.getLogger(__name__)

_LETTERS = "ABCDEFGH"
_ANYONE = "*"  # key of llm_probe's answer: probability that somebody should answer
_LOCAL_TAU = 0.5  # LocalDecider: an agent answers when its own p(yes) is at least even


# the speaker name the session gives every user line whatever user_id perception reports
# (session.USER; a test keeps the two equal)
SESSION_USER = "User"


def _current_speaker(user_id: str, lines: Sequence[Utterance]) -> str:
    """Who is speaking now, as working memory spells them.

    A person the window does not know yet stays themselves (a second person joining), unless the
    window holds the session's generic user lines: then those lines are this person's.
    """
    if user_id and any(u.speaker == user_id for u in lines):
        return user_id
    if any(u.speaker == SESSION_USER for u in lines):
        return SESSION_USER
    return user_id


def _lines_since(lines: Sequence[Utterance], speakers: set[str]) -> int:
    """How many lines ago one of ``speakers`` last spoke (1 = the last line); 0 when never."""
    for back, u in enumerate(reversed(lines), start=1):
        if u.speaker in speakers:
            return back
    return 0


def _spoke_after(lines: Sequence[Utterance], agent: str, since_user: int) -> bool:
    """Whether ``agent`` spoke after the speaker's own last line (``since_user`` lines ago; 0 = never)."""
    back = _lines_since(lines, {agent})
    return back > 0 and (since_user == 0 or back < since_user)


def _recency(lines: Sequence[Utterance], speakers: set[str]) -> float:
    """1 / lines since one of ``speakers`` spoke: 1 for the last line, 0 when they have not spoken."""
    back = _lines_since(lines, speakers)
    return 1.0 / back if back else 0.0


class LLMProbeError(RuntimeError):
    """The chat model gave no usable answer to the coordination probe."""


def llm_probe(
    chat: ChatBackend, text: str, names: Sequence[str], context: Sequence[str], *, max_tokens: int = 2
) -> dict[str, float]:
    """Asks the chat model who should answer.

    Returns agent -> probability (an answer of "both" counts for each) and ``"*"`` -> probability
    that anybody should answer.

    The probability comes from the first generated token's log-probabilities over the option
    letters, not from a number the model writes (those are 0.5 almost always).

    Raises:
        LLMProbeError: when no option letter is among the likely first tokens.
    """
    options = [*names, "both" if len(names) == 2 else "all of them", "nobody"]
    lettered = [f"{_LETTERS[i]}) {o}" for i, o in enumerate(options)]
    recent = "\n".join(context[-4:])
    prompt = (
        f"A user is talking with robots named {', '.join(names)}.\n"
        + (f"Recent conversation:\n{recent}\n" if recent else "")
        + f'The user now says: "{text}"\nWho should answer? '
        + " ".join(lettered)
        + "\nAnswer with one letter."
    )
    result = chat.chat([Message("user", prompt)], max_tokens=max_tokens, top_logprobs=10)
    mass = letter_mass(result, len(options))
    if mass is None:
        raise LLMProbeError(f"no option letter in the model's answer {result.text[:40]!r}")
    total = sum(mass)
    both = mass[len(names)] / total
    out = {n: mass[i] / total + both for i, n in enumerate(names)}
    out[_ANYONE] = 1.0 - mass[-1] / total
    return out


def letter_mass(result: ChatResult, n_options: int) -> list[float] | None:
    """Probability mass of each option letter A, B, ... at the first generated position.

    Falls back to the generated letter itself when no letter is among the likely first tokens
    (a backend without log-probabilities); None when there is no letter at all.
    """
    letters = _LETTERS[:n_options]
    mass = [0.0] * n_options
    for token, lp in result.first_token_logprobs.items():
        t = token.strip().rstrip(")").upper()
        if len(t) == 1 and t in letters:
            mass[letters.index(t)] += math.exp(lp)
    if sum(mass) >= 1e-4:
        return mass
    first = result.text.strip()[:1].upper()
    if first and first in letters:
        mass[letters.index(first)] = 1.0
        return mass
    return None


class Coordinator:
    """Scores every agent each turn and selects who answers."""

    def __init__(
        self,
        cfg: CoordinatorConfig,
        model: ScoreModel,
        similarity: SimilarityCache,
        chat: ChatBackend | None = None,
        *,
        max_robot_turns: int = 3,
        llm_timeout_s: float = 20.0,
        addressee: AddresseeModel | None = None,
    ) -> None:
        self.cfg = cfg
        self.addressee = addressee
        self.model = model.with_addressed_share(cfg.addressed_share) if cfg.addressed_share else model
        self.similarity = similarity
        self.chat = chat
        self.max_robot_turns = max_robot_turns
        self.llm_timeout_s = llm_timeout_s
        self._pool = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="coord-llm")
        self._embed_pool = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="coord-embed")
        # the trained model's forward pass runs beside the embedder's, on the other core
        self._addressee_pool = concurrent.futures.ThreadPoolExecutor(1, thread_name_prefix="coord-addressee")

    @property
    def tau(self) -> float:
        return self.model.tau

    def heard(self, text: str) -> concurrent.futures.Future[None] | None:
        """Embeds a line just said (a robot's reply as it goes out) in the background, by both encoders,
        while the robot speaks it: the next decide() then embeds only the user's words."""
        if not text.strip():
            return None
        try:
            return self._embed_pool.submit(self._embed_heard, text)
        except RuntimeError:  # closed: nothing to prepare for
            return None

    def _embed_heard(self, text: str) -> None:
        try:
            self.similarity.vectors([text])
            if self.addressee is not None:
                self.addressee.warm([text])
        except Exception as exc:  # noqa: BLE001 - a head start only: decide() embeds what is missing
            log.warning("could not embed a heard line ahead: %s", exc)

    def _addressee_scores(
        self, text: str, lines: Mapping[str, Sequence[str]]
    ) -> concurrent.futures.Future[dict[str, float]] | None:
        """The trained model's scores, computing on their own thread while the caller embeds."""
        if self.addressee is None:
            return None
        try:
            return self._addressee_pool.submit(self.addressee.scores, text, lines)
        except RuntimeError:  # closed: score here, as before the thread existed
            done: concurrent.futures.Future[dict[str, float]] = concurrent.futures.Future()
            done.set_result(self.addressee.scores(text, lines))
            return done

    def features(
        self, text: str, candidates: Sequence[Candidate], memory: WorkingMemory, addressing: Addressing
    ) -> tuple[dict[str, float], dict[str, dict[str, float]]]:
        """x_t for the turn and x_i for every agent (model probabilities left at 0).

        Everything here is what the live system has: the words, the shared window and the cues.
        Nobody's dialogue-act or addressee annotations are used, so the evaluation that fits these
        features on dev data computes them through this same method.
        """
        names = {c.name for c in candidates}
        lines = list(memory)
        said = {c.name: memory.said_by(c.name) for c in candidates}
        trained_scores = self._addressee_scores(text, said)
        user_id = candidates[0].observation.user_id if candidates else ""
        speaker = _current_speaker(user_id, lines)
        last = memory.last_robot_speaker(names)
        recent = {name: lines_of[-4:] for name, lines_of in said.items()}
        human_last = next(
            (u.text for u in reversed(lines) if u.speaker not in names and u.speaker != speaker), None
        )
        # whatever is not cached yet is embedded in one batch, not one call per candidate
        self.similarity.vectors([text, *(t for r in recent.values() for t in r), *filter(None, [human_last])])
        sims = {c.name: self.similarity.max_similarity(text, recent[c.name]) for c in candidates}
        sims_last = {c.name: self.similarity.max_similarity(text, recent[c.name][-1:]) for c in candidates}
        anyone_named = bool(addressing.named)
        prev = lines[-1] if lines else None
        other_human_last = prev is not None and prev.speaker not in names and prev.speaker != speaker
        robot_last = [recent[c.name][-1] for c in candidates if recent[c.name]]
        human_sim = self.similarity.max_similarity(text, [human_last]) if human_last else 0.0
        robot_sim = max((sims_last[c.name] for c in candidates if recent[c.name]), default=0.0)
        turn = {
            "any_named": float(anyone_named),
            "robot_spoke_last": float(prev is not None and prev.speaker in names),
            "max_sim": max(sims.values(), default=0.0),
            **turn_features(text),
            "any_facing": float(any(c.observation.cues.user_facing for c in candidates)),
            "llm_respond": 0.0,
            "robot_recency": _recency(lines, names),
            "other_human_last": float(other_human_last),
            "answers_human": float(other_human_last and prev is not None and is_question(prev.text)),
            "same_speaker_last": float(prev is not None and prev.speaker == speaker),
            "robot_mentioned": float(any(n not in addressing.vocative for n in addressing.named)),
            "human_sim_margin": human_sim - robot_sim if human_last and robot_last else 0.0,
        }
        trained = trained_scores.result() if trained_scores is not None else {}
        own = [u.text for u in lines if u.speaker == speaker][-4:]
        since_user = _lines_since(lines, {speaker})
        words = content_words(text)
        per_agent: dict[str, dict[str, float]] = {}
        for c in candidates:
            others = [s for n, s in sims.items() if n != c.name]
            facing = c.observation.cues.user_facing
            faced_elsewhere = any(o.observation.cues.user_facing for o in candidates if o.name != c.name)
            theirs = recent[c.name]
            heard = set().union(*(content_words(t) for t in theirs)) if theirs else set()
            aliases = (c.name, *c.aliases)
            per_agent[c.name] = {
                "named": float(c.name in addressing.named),
                "other_named": float(anyone_named and c.name not in addressing.named),
                "last_speaker": float(last == c.name),
                "sim": sims[c.name],
                "sim_margin": sims[c.name] - (max(others) if others else 0.0),
                "facing": 1.0 if facing else (-1.0 if faced_elsewhere else 0.0),
                "volunteer": c.volunteer,
                "llm_share": 0.0,
                "sim_last": sims_last[c.name],
                "recency": _recency(lines, {c.name}),
                "asked_question": float(bool(theirs) and is_question(theirs[-1])),
                "spoke_since_user": float(_spoke_after(lines, c.name, since_user)),
                "mentions_user": float(bool(user_id) and any(mentions(t, user_id) for t in theirs)),
                "user_mentioned": float(any(mentions(t, a) for t in own for a in aliases)),
                "overlap": len(words & heard) / len(words) if words else 0.0,
                "addressee": trained.get(c.name, 0.0),
                "addressee_margin": trained.get(c.name, 0.0) - max(
                    (v for n, v in trained.items() if n != c.name), default=0.0),
            }
        return turn, per_agent

    def decide(
        self, turn: int, text: str, candidates: Sequence[Candidate], memory: WorkingMemory
    ) -> Decision:
        """Selects the agents that answer ``text``, in order, with scores, reasons and the outcome."""
        decision = self._with_outcome(self._decide(turn, text, candidates, memory))
        log.info("turn %d: %s %s (%s)", turn, decision.outcome, ", ".join(decision.selected) or "-",
                 decision.outcome_reason)
        return decision

    def _with_outcome(self, d: Decision) -> Decision:
        """answer / silent, and with cfg.outcomes wait / unclear / to_group, from the scores against tau."""
        ranked = sorted(d.scores, key=lambda s: -s.score)
        on = self.cfg.outcomes
        standby: tuple[str, ...] = ()
        if d.selected and on and (d.rule == "all" or len(d.selected) > 1):
            outcome = "to_group"
            why = (
                "everyone addressed" if d.rule == "all" else f"{len(d.selected)} robots reach tau={d.tau:.2f}"
            )
        elif d.selected:
            outcome, why = "answer", f"rule {d.rule}"
            top = next((s.score for s in ranked if s.agent == d.selected[0]), 0.0)
            runner = next((s for s in ranked if s.agent not in d.selected), None)
            if d.rule == "model":
                why = f"{d.selected[0]} r={top:.2f} >= tau={d.tau:.2f}"
                if on and runner is not None and runner.score >= self.cfg.wait_ratio * top:
                    outcome, standby = "wait", (runner.agent,)
                    ratio = self.cfg.wait_ratio
                    why += f"; {runner.agent} r={runner.score:.2f} >= {ratio:.2f} x {top:.2f}: it waits"
        else:
            outcome, why = "silent", f"rule {d.rule}"
            if d.rule == "model" and ranked:
                why = f"best r={ranked[0].score:.2f} < tau={d.tau:.2f}"
                if on and ranked[0].score >= d.tau - self.cfg.unclear_margin:
                    outcome, standby = "unclear", (ranked[0].agent,)
                    why += f" by less than {self.cfg.unclear_margin:.2f}: {ranked[0].agent} checks"
        return replace(d, outcome=outcome, standby=standby, outcome_reason=why)

    def _decide(
        self, turn: int, text: str, candidates: Sequence[Candidate], memory: WorkingMemory
    ) -> Decision:
        start = time.perf_counter()
        if not text.strip():
            return Decision(turn, (), (), "empty", self.tau, time.perf_counter() - start)
        addressing = find_addressing(
            text, {c.name: (c.name, *c.aliases) for c in candidates}, self.cfg.name_match_threshold
        )
        turn_x, feats = self.features(text, candidates, memory, addressing)
        cap = min(self.cfg.top_k, self.max_robot_turns)
        decided = addressing.decided
        if decided is not None and not addressing.everyone:
            scores = self._scores(turn_x, feats, addressing, llm=None, selected=set(decided))
            return Decision(turn, decided[:cap], scores, "name", self.tau, time.perf_counter() - start)
        if addressing.everyone:
            scores = self._scores(turn_x, feats, addressing, llm=None, selected={c.name for c in candidates})
            order = tuple(s.agent for s in sorted(scores, key=lambda s: -s.score))
            return Decision(turn, order[:cap], scores, "all", self.tau, time.perf_counter() - start)

        llm: Mapping[str, float] | None = None
        error = ""
        if self.cfg.use_llm and self.model.uses_llm and self.chat is not None:
            try:
                llm = self._probe(text, [c.name for c in candidates], memory.lines())
            except (LLMProbeError, BackendError, concurrent.futures.TimeoutError) as exc:
                error = f"{type(exc).__name__}: {exc}"
        if error:
            named = tuple(n for n in addressing.named)
            log.warning(
                "turn %d: coordinator model failed (%s); failing closed to %s", turn, error, named or "nobody"
            )
            scores = self._scores(turn_x, feats, addressing, llm=None, selected=set(named))
            return Decision(
                turn, named[:cap], scores, "fail_closed", self.tau, time.perf_counter() - start, error
            )

        chance = 1.0 / max(1, len(candidates))
        if llm is not None:
            turn_x["llm_respond"] = llm.get(_ANYONE, 0.5) - 0.5
            for name in feats:
                feats[name]["llm_share"] = llm.get(name, chance) - chance
        raw = self.model.scores(turn_x, feats)
        chosen = self.model.select(raw, cap)
        scores = self._scores(turn_x, feats, addressing, llm=llm, selected=set(chosen))
        return Decision(turn, tuple(chosen), scores, "model", self.tau, time.perf_counter() - start)

    def _probe(self, text: str, names: list[str], context: list[str]) -> dict[str, float]:
        assert self.chat is not None
        future = self._pool.submit(llm_probe, self.chat, text, names, context, max_tokens=self.cfg.max_tokens)
        return future.result(timeout=self.llm_timeout_s)

    def _scores(
        self,
        turn_x: Mapping[str, float],
        feats: Mapping[str, Mapping[str, float]],
        addressing: Addressing,
        *,
        llm: Mapping[str, float] | None,
        selected: set[str],
    ) -> tuple[AgentScore, ...]:
        raw = self.model.scores(turn_x, feats)
        return tuple(
            AgentScore(name, round(raw[name], 4), name in selected,
                       _reason(name, f, raw[name], self.tau, addressing, llm), {**turn_x, **f})
            for name, f in feats.items()
        )

    def close(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)
        self._embed_pool.shutdown(wait=False, cancel_futures=True)
        self._addressee_pool.shutdown(wait=False, cancel_futures=True)


def _reason(
    name: str,
    f: Mapping[str, float],
    r: float,
    tau: float,
    addressing: Addressing,
    llm: Mapping[str, float] | None,
) -> str:
    parts = []
    if name in addressing.vocative:
        parts.append("addressed by name")
    elif name in addressing.named:
        parts.append("name mentioned")
    elif f.get("other_named"):
        parts.append("another robot was named")
    if addressing.everyone:
        parts.append("everyone addressed")
    if f.get("last_speaker"):
        parts.append("spoke last")
    if f.get("facing", 0) > 0:
        parts.append("user faces it")
    parts.append(f"similarity {f.get('sim', 0.0):.2f}")
    if llm is not None:
        parts.append(f"model p={llm.get(name, 0.0):.2f}")
    parts.append(f"r={r:.2f} {'>=' if r >= tau else '<'} tau={tau:.2f}")
    return "; ".join(parts)


class LocalDecider:
    """The without-coordination baseline: each agent decides alone whether to answer.

    An agent sees only its own observation and the shared conversation: it answers when it is
    named, and otherwise asks the chat model "should you answer?" about itself, with the user's
    words and the recent lines (so a turn that names another robot is for the model to notice).
    Nothing arbitrates between agents, so both may talk.
    """

    def __init__(self, chat: ChatBackend | None, cfg: CoordinatorConfig) -> None:
        self.chat = chat
        self.cfg = cfg

    @property
    def tau(self) -> float:
        return _LOCAL_TAU

    def close(self) -> None:
        """Nothing to release: the chat backend belongs to the session."""

    def heard(self, text: str) -> None:
        """Nothing to prepare: each agent's question to the model is asked at decide time."""

    def decide(
        self, turn: int, text: str, candidates: Sequence[Candidate], memory: WorkingMemory
    ) -> Decision:
        start = time.perf_counter()
        if not text.strip():
            return Decision(turn, (), (), "empty", _LOCAL_TAU, time.perf_counter() - start)
        scores = []
        for c in candidates:
            addressing = find_addressing(text, {c.name: (c.name, *c.aliases)}, self.cfg.name_match_threshold)
            if c.name in addressing.named:
                p, why = 1.0, "named itself"
            else:
                p, why = self._ask(c.name, text, memory.lines())
            scores.append(AgentScore(c.name, round(p, 4), p >= _LOCAL_TAU, why))
        selected = tuple(s.agent for s in scores if s.addressed)
        return Decision(turn, selected, tuple(scores), "local", _LOCAL_TAU, time.perf_counter() - start)

    def _ask(self, name: str, text: str, context: list[str]) -> tuple[float, str]:
        if self.chat is None:
            return 1.0, "no model: answers everything"
        recent = "\n".join(context[-4:])
        prompt = (
            f"You are {name}, a robot in a conversation.\n"
            + (f"Recent conversation:\n{recent}\n" if recent else "")
            + f'The user says: "{text}"\nShould you, {name}, answer? A) yes B) no\nAnswer with one letter.'
        )
        try:
            result = self.chat.chat(
                [Message("user", prompt)], max_tokens=self.cfg.max_tokens, top_logprobs=10
            )
        except BackendError as exc:
            return 1.0, f"model failed ({exc}); answers"
        mass = letter_mass(result, 2)
        if mass is None:
            # nothing parseable: without a coordinator there is nobody to hold the robot back
            return 1.0, f"model said {result.text[:10]!r}; answers"
        p = mass[0] / sum(mass)
        return p, f"own model p(yes)={p:.2f}"
