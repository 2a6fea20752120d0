"""A conversation session: one user, several robot agents, one turn after another.

For each user turn the session runs the data path in order and logs every stage to the JSONL
transcript: input checks -> perception (one observation per agent) -> memory recall ->
coordination -> for each selected agent in turn: planning, twin validation, execution ->
memory storage (off the response path).
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

from m2hri_edge.agent import Agent
from m2hri_edge.backends.base import ChatBackend, ContrastCache, Embedder, PrefixCache, StreamingChat
from m2hri_edge.backends.model_lock import background_priority
from m2hri_edge.config import AppConfig, ConfigError, resolve_path
from m2hri_edge.coordination import outcomes
from m2hri_edge.coordination.coordinator import Coordinator, LocalDecider
from m2hri_edge.coordination.scoring import ScoreModel, SimilarityCache
from m2hri_edge.dispatch import REJECTED, AgentTurn, Dispatcher, rejection
from m2hri_edge.execution.base import Executor, RecordingExecutor
from m2hri_edge.execution.queue import ActionQueue
from m2hri_edge.planning.actions import ActionLibrary
from m2hri_edge.planning.planner import Planner
from m2hri_edge.planning.requests import ActionRequest, find_requests, requests_for
from m2hri_edge.transcript import Transcript
from m2hri_edge.types import (
    Action,
    Decision,
    ExecutionResult,
    Observation,
    Policy,
    Utterance,
    VisualCues,
    new_id,
)
from m2hri_edge.user_input import clean_input
from m2hri_edge.working_memory import WorkingMemory

log = logging.getLogger(__name__)

USER = "User"


class ActionGate(Protocol):
    """Validates a policy before anything moves (the twin implements it)."""

    def review(self, robot_id: str, actions: Sequence[Action], start: Any = None) -> list[tuple[Any, Any]]:
        """One (verdict, approval) per action, judged against the state the previous ones leave
        (the first from ``start``, an earlier verdict's ``end_state``, when given)."""
        ...


class Perceiver(Protocol):
    """Turns the user's input and each robot's camera into one observation per agent."""

    def observe(self, turn: int, user_id: str, text: str | None = None, audio: Any = None,
                frames: Mapping[str, Any] | None = None, *,
                interrupted: Sequence[str] = ()) -> dict[str, Observation]:
        ...

    def reset(self, user_id: str | None = None) -> None:
        ...


@dataclass
class TurnResult:
    """Everything one user turn produced."""

    turn: int
    text: str
    decision: Decision
    answers: list[AgentTurn]
    observations: dict[str, Observation]
    timings: dict[str, float]
    problems: list[str]

    @property
    def speakers(self) -> tuple[str, ...]:
        """Agents that actually said or did something, in order."""
        return tuple(a.agent for a in self.answers if a.policy.actions)


class Session:
    """Runs turns through the whole loop. Build one with :func:`build_session`."""

    def __init__(
        self,
        cfg: AppConfig,
        agents: Sequence[Agent],
        coordinator: Coordinator | LocalDecider,
        executor: Executor,
        *,
        gate: ActionGate | None = None,
        perception: Perceiver | None = None,
        transcript: Transcript | None = None,
        on_event: Callable[[str, dict[str, Any]], None] | None = None,
        session_id: str | None = None,
        camera: Callable[[str], Any] | None = None,
    ) -> None:
        self.cfg = cfg
        self.agents = {a.name: a for a in agents}
        self.coordinator = coordinator
        self.executor = executor
        self.gate = gate
        self.perception = perception
        self.transcript = transcript or Transcript(None)
        self.on_event = on_event
        # agent name -> that robot's current camera frame (the twin's head camera in twin-only mode)
        self.camera = camera
        self._interrupted: tuple[str, ...] = ()
        # agent -> (actions, verdicts) of the planner's last twin review in this turn
        self._reviewed: dict[str, tuple[tuple[Action, ...], list[tuple[Any, Any]]]] = {}
        self.working_memory = WorkingMemory(cfg.session.working_memory_turns)
        # actions run on one worker in dispatch order; planning goes on meanwhile
        self.actions = ActionQueue()
        self._dispatchers: dict[str, Dispatcher] = {}
        self._cues_given: dict[str, int] = {}  # agent -> fillers said so far (they are taken in turn)
        self._streaming = cfg.planner.stream and all(
            isinstance(a.planner.chat, StreamingChat) for a in agents)
        self._recall_pool = ThreadPoolExecutor(1, thread_name_prefix="m2hri-recall") \
            if cfg.session.concurrent_recall else None
        chats = {id(a.planner.chat): a.planner.chat for a in agents}
        self._warm_pool = ThreadPoolExecutor(1, thread_name_prefix="m2hri-warm") \
            if cfg.planner.prewarm and all(isinstance(c, PrefixCache) for c in chats.values()) else None
        self._in_turn = threading.Event()
        self._last_user = cfg.session.user_id
        self.session_id = session_id or new_id()
        self.user_id = cfg.session.user_id
        self.turn_index = 0
        self._log("session_start", 0, session_id=self.session_id, config=cfg.source,
                  coordination=cfg.session.coordination, long_term_memory=cfg.memory.long_term,
                  agents=[{"name": a.name, "robot_id": a.robot_id, "pose": list(a.profile.pose),
                           "personality": a.personality.as_dict()} for a in agents])
        self._prewarm()

    # -- one turn -----------------------------------------------------------------------------------

    def turn(
        self,
        raw: str | bytes = "",
        *,
        user_id: str | None = None,
        audio: Any = None,
        frames: Mapping[str, Any] | None = None,
    ) -> TurnResult:
        """Runs one user turn; never raises because of what the user said."""
        self._in_turn.set()
        try:
            return self._turn(raw, user_id=user_id, audio=audio, frames=frames)
        finally:
            self._in_turn.clear()
            self._prewarm()

    def _turn(self, raw: str | bytes, *, user_id: str | None, audio: Any,
              frames: Mapping[str, Any] | None) -> TurnResult:
        self.turn_index += 1
        t = self.turn_index
        timings: dict[str, float] = {}
        start = time.perf_counter()
        user_id = user_id or self.user_id
        text, problems = clean_input(raw, self.cfg.session.max_input_chars)
        if audio is not None:
            # the words come from speech; nothing typed is expected
            problems = [p for p in problems if not p.startswith("empty input")]
        for p in problems:
            log.warning("turn %d: %s", t, p)

        mark = time.perf_counter()
        observations = self._observe(t, user_id, text, audio, frames, problems)
        if observations:
            first = next(iter(observations.values()))
            text, user_id = first.text, first.user_id  # speech replaces typed text; "I'm Alex" sets the user
        timings["perception"] = time.perf_counter() - mark
        self._log("user", t, text=text, user_id=user_id, problems=problems)
        self._last_user = user_id  # who the next turn's prompts will most likely address
        for name, obs in observations.items():
            self._log("observation", t, agent=name, observation=obs.to_dict())

        recall = self._start_recall(observations, timings)
        mark = time.perf_counter()
        candidates = [a.candidate(observations[a.name]) for a in self.agents.values()]
        decision = self.coordinator.decide(t, text, candidates, self.working_memory)
        timings["coordinator"] = time.perf_counter() - mark
        self._log("decision", t, decision=decision.to_dict())
        self._outcome_step(outcomes.before_answers(decision, self.cfg.coordinator.outcomes), t, start)
        cue = self._turn_cue(decision, t, start, timings)
        recalled = recall()
        if text:
            self.working_memory.add(Utterance(USER, text, t))

        requests = self._requests(text)
        answers: list[AgentTurn] = []
        for name in decision.selected:
            asked = requests_for(name, requests, decision.selected)
            if asked:
                self._log("request", t, agent=name, actions=[a.to_dict() for a in asked])
            answers.append(self._answer(self.agents[name], observations[name], recalled[name], t, start,
                                        asked))
        step = outcomes.after_answers(decision, self.cfg.coordinator.outcomes,
                                      {a.agent: bool(a.policy.actions) for a in answers})
        if step is not None and self._outcome_step(step, t, start):
            answers.append(self._answer(self.agents[step.agent], observations[step.agent],
                                        recalled[step.agent], t, start,
                                        requests_for(step.agent, requests, (step.agent,))))
        if answers and cue:
            answers[0].cue = cue
        self.actions.join()
        self._dispatchers.clear()
        timings["planner"] = sum(a.plan_s for a in answers)
        timings["execution"] = sum(r.duration_s for a in answers for r in a.results)
        for key in ("first_action", "first_speech"):
            firsts = [getattr(a, f"{key}_s") for a in answers if getattr(a, f"{key}_s") is not None]
            if firsts:
                timings[key] = firsts[0]
        timings["total"] = time.perf_counter() - start
        self._log("timing", t, stages={k: round(v, 4) for k, v in timings.items()})
        self._remember(t, user_id, text, answers)
        return TurnResult(t, text, decision, answers, observations, timings, problems)

    def _observe(self, t: int, user_id: str, text: str, audio: Any, frames: Mapping[str, Any] | None,
                 problems: list[str]) -> dict[str, Observation]:
        """o_t^(i) for every agent; without a perception stage, the typed text alone."""
        if self.perception is not None:
            if frames is None and self.camera is not None:
                frames = {name: self.camera(name) for name in self.agents}
            try:
                return self.perception.observe(t, user_id, text=text or None, audio=audio, frames=frames,
                                               interrupted=self._interrupted)
            except (OSError, ValueError, RuntimeError) as exc:
                # a bad WAV or image must not end the session; carry on with what was typed
                problems.append(f"perception failed ({type(exc).__name__}: {exc}); using the typed text only")
                log.error("turn %d: %s", t, problems[-1])
            finally:
                self._interrupted = ()
        return {n: Observation(n, t, user_id, text, VisualCues(), "text") for n in self.agents}

    def _prewarm(self) -> None:
        """Evaluates how each agent's next prompt begins while the robots talk and the user thinks.

        Runs in the background at the lowest model priority and is skipped once the next turn has
        begun, so it can only save the next turn work, never add a wait beyond the one evaluation
        already running.
        """
        if self._warm_pool is None:
            return
        lines = self.working_memory.lines()
        for agent in self.agents.values():
            others = [n for n in self.agents if n != agent.name]
            prefix = agent.planner.prompt_prefix(agent.name, agent.personality, self._last_user, lines,
                                                 others)
            chat = agent.planner.chat
            if isinstance(chat, PrefixCache):
                self._warm_pool.submit(self._warm, chat.warm, prefix)
            contrast = agent.planner.guided_contrast(agent.name, agent.personality, prefix)
            if contrast and isinstance(agent.planner.chat, ContrastCache):
                # persona guidance reads every reply under this prompt too (planner.persona_guidance)
                self._warm_pool.submit(self._warm, agent.planner.chat.warm_contrast, contrast)

    def ready(self, timeout: float | None = None) -> bool:
        """Waits until the prompt pre-evaluations queued so far have run; False if ``timeout`` passed first.

        At start-up that is each agent's system prompt, the longest part of its first prompt: a
        session that waits for it before the user's first words answers the first turn as fast
        as the later ones (the start-up itself then takes that long; ``bench loop`` reports it).
        """
        if self._warm_pool is None:
            return True
        try:
            self._warm_pool.submit(lambda: None).result(timeout)
        except TimeoutError:
            return False
        return True

    def _warm(self, warm: Callable[[list[Any]], None], prefix: list[Any]) -> None:
        if self._in_turn.is_set():
            return
        try:
            with background_priority():
                warm(prefix)
        except Exception as exc:  # an optimization must never break the session
            log.warning("could not pre-evaluate a prompt prefix: %s", exc)

    def _start_recall(self, observations: Mapping[str, Observation],
                      timings: dict[str, float]) -> Callable[[], dict[str, tuple[str, Any]]]:
        """m_t for every agent, beside the coordinator when configured; call the result to get it."""

        def recall() -> dict[str, tuple[str, Any]]:
            mark = time.perf_counter()
            out = {n: self.agents[n].recall(observations[n]) for n in self.agents}
            timings["retrieval"] = time.perf_counter() - mark
            return out

        if self._recall_pool is None:
            done = recall()
            return lambda: done
        return self._recall_pool.submit(recall).result

    def _dispatcher(self, agent: Agent, t: int, turn_start: float) -> Dispatcher:
        if agent.name not in self._dispatchers:
            self._dispatchers[agent.name] = Dispatcher(self, agent, t, turn_start)
        return self._dispatchers[agent.name]

    def _turn_cue(self, decision: Decision, t: int, turn_start: float,
                  timings: dict[str, float]) -> tuple[Action, ...]:
        """Shows at once that a robot has taken the turn, as people do while they think of a reply.

        Rule-chosen by personality, never by the model: an extraverted robot says one of its short
        fillers ("Hmm!"), taking them in turn, the others nod. The twin validates the cue like any action.
        """
        if not self.cfg.session.turn_cue or not decision.selected:
            return ()
        agent = self.agents[decision.selected[0]]
        fillers = agent.behaviour.fillers
        if fillers:
            given = self._cues_given.get(agent.name, 0)
            self._cues_given[agent.name] = given + 1
            cue = Action("speak", {"text": fillers[given % len(fillers)]})
        else:
            cue = Action("gesture", {"name": "nod"})
        rejected = self._dispatcher(agent, t, turn_start).offer(cue, cue=True)
        if rejected:
            log.info("%s: no turn-taking cue: %s", agent.name, rejected)
            return ()
        timings["cue"] = time.perf_counter() - turn_start
        self._log("cue", t, agent=agent.name, action=cue.to_dict(), at_s=round(timings["cue"], 4))
        return (cue,)

    def _outcome_step(self, step: outcomes.OutcomeStep | None, t: int, turn_start: float) -> bool:
        """Logs an outcome's step and carries out its action; True when a waiting robot must answer now."""
        if step is None:
            return False
        self._log("outcome", t, **step.to_dict())
        if step.action is not None:
            rejected = self._dispatcher(self.agents[step.agent], t, turn_start).offer(step.action, cue=True)
            if rejected:
                log.info("%s: no %s for the %s turn: %s", step.agent, step.action.name, step.outcome,
                         rejected)
        return step.kind == "answer_instead"

    def _requests(self, text: str) -> list[ActionRequest]:
        """The library actions the user's words ask of the robots (planning.requests)."""
        if not text or not self.agents:
            return []
        library = next(iter(self.agents.values())).capabilities
        names = {a.name: (a.name, *a.profile.aliases) for a in self.agents.values()}
        return find_requests(text, library, names, self.cfg.coordinator.name_match_threshold)

    def _answer(self, agent: Agent, observation: Observation, recalled: tuple[str, Any], t: int,
                turn_start: float, requested: tuple[Action, ...] = ()) -> AgentTurn:
        others = [n for n in self.agents if n != agent.name]
        memories, hits = recalled
        dispatcher = self._dispatcher(agent, t, turn_start)
        mark = time.perf_counter()
        if self._streaming:
            policy = agent.plan(observation, self.working_memory.lines(), others, memories,
                                dispatch=dispatcher.offer, hits=hits, requested=requested)
        else:
            policy = agent.plan(observation, self.working_memory.lines(), others, memories,
                                self._review_fn(agent), hits=hits, requested=requested)
        plan_s = time.perf_counter() - mark
        self._log("policy", t, agent=agent.name, policy=policy.to_dict(), plan_s=round(plan_s, 4))
        if not self._streaming:
            self.actions.join()  # a cue, if any, has run: the twin reviews from where it left the robot
            for action, approval in zip(policy.actions, self._approvals(agent, policy), strict=True):
                dispatcher.submit(action, approval)
        if policy.speech:
            self.working_memory.add(Utterance(agent.name, policy.speech, t))
            self.coordinator.heard(policy.speech)
        return dispatcher.finish(policy, plan_s)

    def _review_fn(self, agent: Agent) -> Callable[[tuple[Action, ...]], list[str]] | None:
        if self.gate is None:
            return None
        gate = self.gate

        def review(actions: tuple[Action, ...]) -> list[str]:
            verdicts = gate.review(agent.robot_id, actions)
            self._reviewed[agent.name] = (actions, verdicts)
            out = []
            for action, (verdict, _) in zip(actions, verdicts, strict=True):
                self._log("verdict", self.turn_index, agent=agent.name, action=action.to_dict(),
                          accepted=bool(verdict.accepted), reasons=list(verdict.reasons))
                if not verdict.accepted:
                    out.append(rejection(action, verdict))
            return out

        return review

    def _approvals(self, agent: Agent, policy: Policy) -> list[Any]:
        """Approvals for the final policy: the planner's last review when it judged exactly these
        actions, else a fresh review (the planner's fallback keeps only part of what it reviewed)."""
        reviewed = self._reviewed.pop(agent.name, None)
        if self.gate is None or not policy.actions:
            return [None] * len(policy.actions)
        if reviewed is not None and reviewed[0] == policy.actions:
            verdicts = reviewed[1]
        else:
            verdicts = self.gate.review(agent.robot_id, policy.actions)
        return [approval if verdict.accepted else REJECTED for verdict, approval in verdicts]

    def _execute(self, agent: Agent, action: Action, approval: Any) -> ExecutionResult:
        if approval is REJECTED:
            return ExecutionResult(agent.name, action, ok=False, detail="twin rejected the final policy")
        try:
            if approval is not None:
                return self.executor.execute_approved(agent.name, action, approval)
            return self.executor.execute(agent.name, action)
        except Exception as exc:  # a robot failure must not end the session
            log.error("%s: executing %s raised %s", agent.name, action, exc)
            return ExecutionResult(agent.name, action, ok=False, detail=f"{type(exc).__name__}: {exc}")

    def _remember(self, t: int, user_id: str, text: str, answers: list[AgentTurn]) -> None:
        if not text:
            return
        replies = [(a.agent, a.policy.speech) for a in answers if a.policy.speech]
        for agent in self.agents.values():
            if agent.memory is None:
                continue
            from m2hri_edge.memory import MemoryTurn

            try:
                agent.memory.remember(MemoryTurn(user_id=user_id, session_id=self.session_id, turn=t,
                                                 user_text=text, replies=tuple(replies),
                                                 timestamp=time.time()))
            except Exception as exc:
                log.error("%s: could not queue the memory write: %s", agent.name, exc)

    def _log(self, kind: str, turn: int, **payload: Any) -> None:
        self.transcript.write(kind, turn, **payload)
        if self.on_event is not None:
            self.on_event(kind, {"turn": turn, **payload})

    def stop(self) -> int:
        """Stops every robot now: drops the actions not yet started, then stops what is running.

        Returns how many queued actions were dropped. Planning goes on; the agents' next actions are
        refused only if the robot reports a failure.
        """
        dropped = self.actions.clear()
        self.executor.stop()
        self._log("stop", self.turn_index, dropped=dropped)
        return dropped

    def note_interruption(self, agents: Sequence[str]) -> None:
        """The user barged in on these agents; their next observation says so."""
        self._interrupted = tuple(agents)

    def reset(self, user_id: str | None = None) -> None:
        """Starts a new session with empty working memory (long-term memory stays)."""
        self.working_memory.reset()
        if user_id:
            self.user_id = user_id
        if self.perception is not None:
            self.perception.reset(self.user_id)
        self.session_id = new_id()
        self._last_user = self.user_id
        self._log("session_start", self.turn_index, session_id=self.session_id, reset=True)
        self._prewarm()

    def close(self) -> None:
        self.actions.close()
        for pool in (self._recall_pool, self._warm_pool):
            if pool is not None:
                pool.shutdown(wait=True, cancel_futures=True)
        for agent in self.agents.values():
            if agent.memory is not None:
                agent.memory.flush(30.0)
                agent.memory.close()
        self.coordinator.close()
        self._log("session_end", self.turn_index)
        self.transcript.close()



# ------------------------------------------------------------------------------------------------


@dataclass
class Components:
    """The shared heavy parts a session is built from (reusable across sessions in one process)."""

    chat: ChatBackend
    embedder: Embedder
    library: ActionLibrary


def _addressee_model(cfg: AppConfig, model: ScoreModel, embedder: Embedder) -> Any:
    """The trained addressee model when the weights file weighs its features (loaded on first use)."""
    if not model.uses_addressee:
        return None
    from m2hri_edge.coordination.addressee_model import load_addressee_model

    if not cfg.coordinator.addressee_model:
        raise ConfigError(f"{cfg.source}: coordinator.addressee_model is empty but "
                          f"{cfg.coordinator.weights_file} weighs the addressee model's features; "
                          f"name the model or refit the weights without it")
    name = cfg.coordinator.addressee_model
    setting = str(resolve_path(cfg, name)) if Path(name).suffix else name
    return load_addressee_model(setting, trunk_of=embedder)


def load_components(cfg: AppConfig, *, chat: ChatBackend | None = None, embedder: Embedder | None = None,
                    library: ActionLibrary | None = None) -> Components:
    """Creates the chat model, the embedder and the action library named in ``cfg``."""
    from m2hri_edge.backends.factory import make_chat_backend, make_embedder

    return Components(
        chat=chat or make_chat_backend(cfg.llm),
        embedder=embedder or make_embedder(cfg.embed),
        library=library or ActionLibrary.from_twin(cfg.planner.max_speech_chars),
    )


def build_session(
    cfg: AppConfig,
    components: Components,
    *,
    executor: Executor | None = None,
    gate: ActionGate | None = None,
    perception: Perceiver | None = None,
    transcript_path: Path | None = None,
    echo: Callable[[str], None] | None = None,
    camera: Callable[[str], Any] | None = None,
) -> Session:
    """Wires one session from a config and shared components."""
    planner = Planner(components.chat, components.library, cfg.planner, n_ctx=cfg.llm.n_ctx,
                      max_tokens=cfg.llm.max_tokens, remembers=cfg.memory.long_term)
    memories: dict[str, Any] = {}
    session_id = new_id()
    try:
        if cfg.memory.long_term:
            from m2hri_edge.memory import open_memory

            for a in cfg.agents:
                memories[a.name] = open_memory(a.name, cfg.memory, embedder=components.embedder,
                                               chat=components.chat, session_id=session_id)
        coordinator = _coordinator(cfg, components)
    except BaseException:
        for memory in memories.values():  # their locks would keep the next run out
            memory.close()
        raise
    agents = [Agent(a, components.library, planner, memories.get(a.name)) for a in cfg.agents]
    return Session(cfg, agents, coordinator, executor or RecordingExecutor(echo), gate=gate,
                   perception=perception, transcript=Transcript(transcript_path), session_id=session_id,
                   camera=camera)


def _coordinator(cfg: AppConfig, components: Components) -> Coordinator | LocalDecider:
    if cfg.session.coordination == "none":
        return LocalDecider(components.chat, cfg.coordinator)
    model = ScoreModel.load(resolve_path(cfg, cfg.coordinator.weights_file))
    return Coordinator(cfg.coordinator, model, SimilarityCache(components.embedder), components.chat,
                       max_robot_turns=cfg.session.max_consecutive_robot_turns,
                       llm_timeout_s=cfg.llm.timeout_s,
                       addressee=_addressee_model(cfg, model, components.embedder))
