"""The planner R_i: pi_t = Planner(o_t, c_t, m_t, B, Gamma), an ordered list of actions.

One call to the shared chat model per attempt, constrained by the JSON schema generated from the
action library and the agent's behaviour limits. What comes back is parsed and validated as a
whole; an invalid reply gets one retry with the errors fed back, then the safe fallback (no motion,
no speech). Speech that breaks character gets one regeneration, then the offending sentences are
removed. Twin rejections get one replan; if the plan is still rejected only its speech is kept.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

from m2hri_edge.backends.base import BackendError, ChatBackend, Message, PrefillChat, StreamingChat
from m2hri_edge.config import Personality, PlannerConfig
from m2hri_edge.personality import (
    VOICED_EXAMPLE_USER,
    Behaviour,
    behaviour_of,
    character_violations,
    opposite,
    persona_block,
    style_rules,
    voiced_reply,
)
from m2hri_edge.perspective import FIRST_PERSON, asks_about_user, display_name
from m2hri_edge.planning.actions import MOTION_ACTIONS, ActionLibrary
from m2hri_edge.planning.checks import (
    Dispatch,
    StreamChecks,
    cap_motions,
    limit_speech,
    role_violations,
    speech_in_role,
)
from m2hri_edge.planning.prompt import DEFAULT_EXAMPLE, Example, system_prompt
from m2hri_edge.planning.requests import place, told_doing
from m2hri_edge.planning.retries import Retry, ask_again, budget_key, describe_retry, remind, shown_its_reply
from m2hri_edge.planning.speech import (
    action_without_cut_sentence,
    answer_opening,
    drop_echoed_sentences,
    echoed,
    memory_focus,
    memory_words,
    respelt,
    spoken_lines,
    uses_memory,
)
from m2hri_edge.planning.stream import PolicyStream
from m2hri_edge.types import Action, Observation, Policy

log = logging.getLogger(__name__)

# review(actions) -> one message per rejected action (empty when the twin accepts the policy)
Review = Callable[[tuple[Action, ...]], list[str]]
# allows(retry) -> whether the budget of that retry's kind has a try left
Allows = Callable[[Retry], bool]

# a speech-first policy's fixed opening: with a PrefillChat backend it is evaluated with the prompt
# (one batch) instead of generated, and the model starts on the first word of its answer
SPEECH_OPENING = '{"actions": [{"do": "speak", "text": "'
# a refused reply is retried from the opening plus a discourse marker, after which small models answer;
# no space after it: the model's next token brings its own
AFTER_REFUSAL = "Well,"
_ACTION_TOKENS = 18  # tokens one compact action object takes, text excluded
_PROMPT_MARGIN = 24  # chat-template tokens the backend adds around messages


@dataclass(frozen=True)
class PlanRequest:
    """Everything one agent plans from for one turn."""

    observation: Observation
    context: Sequence[str]  # working memory c_t, oldest first
    memories: str = ""  # m_t rendered by long-term memory ("" when off or nothing found)
    others: Sequence[str] = ()  # names of the other robots present
    # what the recalled memories say about the user (memory.records.user_statements)
    stated: Sequence[str] = ()
    # the cosine similarity of each of ``stated`` to the user's words, when the memory check applies
    # (AgentMemory.relevance); () when not measured
    relevance: Sequence[float] = ()
    # what the robots said in the recalled episodes (memory.records.recalled_replies): never said again
    said_before: Sequence[str] = ()
    # library actions the user asked this robot for (planning.requests): placed first, the model adds words
    requested: tuple[Action, ...] = ()
    # requested actions the twin refused: the model is told it cannot do them now
    refused: tuple[Action, ...] = ()


@dataclass(frozen=True)
class _Turn:
    """What one agent's turn is planned under: its request with the requested actions placed, its limits,
    the schema and what the checks compare the reply with."""

    name: str
    personality: Personality
    request: PlanRequest
    behaviour: Behaviour
    max_tokens: int
    max_chars: int
    max_actions: int
    schema: dict[str, Any]
    recalled: Sequence[str]  # the statements a reply must use (Planner._recalled)
    keys: frozenset[str]  # their memory words (Planner.memory_keys)
    # what the reply may not echo: the user's words, the example reply, the context, the gloss
    previous: list[str]
    user: str  # the user's name as the prompt gives it
    streamed: bool


@dataclass
class _Try:
    """How the next attempt asks the model; each retry changes it (Planner._next_try)."""

    messages: list[Message]
    temperature: float = 0.0  # greedy; a regeneration samples (see PlannerConfig.retry_temperature)
    opening: str = ""  # the speech-first opening (Planner.speech_opening), "" without one
    avoid: list[str] = field(default_factory=list)  # after an echo: lines the regeneration may not copy
    attempts: int = 0


@dataclass(frozen=True)
class _Attempt:
    """What one attempt gave: the policy's actions (the placed ones first), the reply and the retry it
    asks for."""

    actions: tuple[Action, ...]
    raw: str | None  # the model's reply as written; None when the backend gave nothing
    notes: list[str]  # errors to record, besides the retry's own
    retry: Retry | None = None  # the retry asked for; the loop grants it while its kind's budget allows
    failed: bool = False  # the policy is a fallback
    unused: str = ""  # streamed: a first speech that used no memory word (banned on its retry)
    interrupted: bool = False  # the backend failed in the middle of the stream


# with long-term memory on: without it, questions about the user were answered about the robot
class Planner:
    """Plans one agent's policy with the shared chat backend."""

    def __init__(self, chat: ChatBackend, library: ActionLibrary, cfg: PlannerConfig, *, n_ctx: int,
                 max_tokens: int, remembers: bool = False) -> None:
        self.chat = chat
        self.remembers = remembers  # the agents have long-term memory (memory.long_term)
        self.library = library
        self.cfg = cfg
        self.n_ctx = n_ctx
        self.max_tokens = max_tokens

    def token_budget(self, behaviour: Behaviour) -> int:
        """max_tokens for one reply: the speech it may say plus the actions it may take."""
        speech = behaviour.max_chars // 3 + 8
        return min(self.max_tokens, speech + _ACTION_TOKENS * (behaviour.max_motions + 2))

    def messages(self, name: str, personality: Personality, request: PlanRequest,
                 max_tokens: int) -> list[Message]:
        """Builds the prompt, dropping the oldest working memory until it fits the context.

        The user's words close the last message, unquoted, after the conversation, memories and what
        the robot sees in parentheses: asked to reply to a quoted line ('The user says: "..."'),
        the small models copied the line into their answer. When the conversation's last line is
        those same words (the session adds the user's line before the robots answer), it is left
        out: said twice, it only costs prompt evaluation on the response path. With memories recalled,
        words in the first person get a gloss after them, so that "I" is read as the user. The
        personality's style rules open the message (``planner.persona_reminder``), where they are part
        of the prefix evaluated between turns.
        """
        system = system_prompt(name, personality, self.library, request.others, self.remembers,
                               self.example(personality))
        obs = request.observation
        situation: list[str] = []
        seen = obs.cues.describe()
        if seen:
            situation.append(f"You see: {seen}.")
        situation.extend(obs.notes)
        user = display_name(obs.user_id)
        situation.extend(told_doing(request.requested, request.refused, user))
        # the header stays short: a longer one ("..., as you would say it to Ben:") was recited as the answer
        head = [f"What you remember about {user}:\n{request.memories}"] if request.memories else []
        context = list(request.context)
        words = obs.text or "(silence)"
        if context and context[-1].split(": ", 1)[-1] == words:
            context.pop()
        gloss = f"\n({g})" if (g := _gloss(request)) else ""
        budget = self.n_ctx - max_tokens - _PROMPT_MARGIN

        reminder = self._reminder(name, personality)

        def render(ctx: list[str]) -> str:
            convo = ["Conversation so far:", *ctx] if ctx else []
            parts = [*convo, *head, *situation]
            return "\n".join([*reminder, f"You are talking with {user}.", *parts]) if parts else ""

        fixed = self.chat.count_tokens(system) + self.chat.count_tokens(words + gloss) + 8
        while context and fixed + self.chat.count_tokens(render(context)) > budget:
            context.pop(0)
        background = render(context)
        if fixed + self.chat.count_tokens(background) > budget:
            # still too long: only the user's own words can be that large (input is capped upstream)
            keep = max(64, (budget - self.chat.count_tokens(system)
                            - self.chat.count_tokens(background + gloss)) * 3)
            words = words[-keep:]
            log.warning("%s: the user's words cut to the last %d characters to fit n_ctx=%d",
                        name, keep, self.n_ctx)
        if not background:
            return [Message("system", system), Message("user", words)]
        # not a separate assistant turn: an acknowledging '{"actions": []}' there was copied as the reply
        return [Message("system", system), Message("user", f"({background})\n\n{words}{gloss}")]

    def prompt_prefix(self, name: str, personality: Personality, user_id: str, context: Sequence[str],
                      others: Sequence[str]) -> list[Message]:
        """How this agent's next prompt will begin, known before the user speaks again.

        The system prompt and the conversation so far come first in :meth:`messages`; the memories,
        what the robot sees and the user's words, which only the next turn brings, come after. A backend
        that caches KV states can evaluate this prefix while the robots talk, so the next turn only
        evaluates what is new.
        """
        system = system_prompt(name, personality, self.library, others, self.remembers,
                               self.example(personality))
        if not context:
            return [Message("system", system)]
        head = "\n".join([*self._reminder(name, personality),
                          f"You are talking with {display_name(user_id)}.", "Conversation so far:", *context])
        return [Message("system", system), Message("user", f"({head}")]

    def example(self, personality: Personality) -> Example:
        """The system prompt's worked example: in the robot's own voice with ``planner.voiced_example``."""
        if self.cfg.voiced_example:
            return Example(VOICED_EXAMPLE_USER, "nod", voiced_reply(personality))
        return DEFAULT_EXAMPLE

    def contrast(self, name: str, personality: Personality, messages: Sequence[Message]) -> list[Message]:
        """``messages`` as the opposite personality's prompt would read: what persona guidance decodes
        away from (``planner.persona_guidance``); [] for a personality that is neutral on every trait.

        Only the personality's own text differs (its block in the system prompt, the voiced example,
        the reminder): the same conversation, memories, retries and the same words, so that the two
        readings of the reply differ by the character alone.
        """
        other = opposite(personality)
        if other == personality:
            return []
        swaps = [(persona_block(personality), persona_block(other))]
        if self.cfg.voiced_example:
            swaps.append((voiced_reply(personality), voiced_reply(other)))
        mine, theirs = self._reminder(name, personality), self._reminder(name, other)
        if mine and theirs:
            swaps.append((mine[0], theirs[0]))
        out = []
        for m in messages:
            text = m.content
            for old, new in swaps:
                text = text.replace(old, new)
            out.append(Message(m.role, text))
        return out

    def guided_contrast(self, name: str, personality: Personality,
                        messages: Sequence[Message]) -> list[Message]:
        """:meth:`contrast` when persona guidance is on and this backend can continue an opening
        (the path guidance applies to), else []."""
        if self.cfg.persona_guidance <= 0 or not self.speech_opening():
            return []
        return self.contrast(name, personality, messages)

    def _reminder(self, name: str, personality: Personality) -> list[str]:
        """The style rules once more, first in the turn's message (``planner.persona_reminder``)."""
        style = style_rules(personality) if self.cfg.persona_reminder else ""
        return [f"As {name}: {style}"] if style else []

    def memory_keys(self, name: str, request: PlanRequest) -> frozenset[str]:
        """What shows a reply used the memories, when the memory check applies to this turn, else nothing.

        It applies (``planner.memory_check``) when the user asks about themselves or for a suggestion
        and the memories recalled say something about the user that the user's line does not: small
        models answer such questions with a question back or their own hobbies though the answer is in
        the prompt.
        """
        return self._recalled(name, request)[1]

    def checks_memory(self, words: str) -> bool:
        """True when the memory check applies to a turn in which the user said ``words``."""
        return self.cfg.memory_check and asks_about_user(words)

    def _recalled(self, name: str, request: PlanRequest) -> tuple[Sequence[str], frozenset[str]]:
        """The statements the reply should use and their memory words, or nothing (see memory_keys).

        With their relevance measured, only the statements within ``planner.memory_focus_margin`` of
        the nearest one (when it is at least ``planner.memory_focus_floor``), so that a reply using the
        wrong memory does not pass. All of them when the nearest statements say nothing the user's
        words do not.
        """
        if not (request.stated and self.checks_memory(request.observation.text)):
            return (), frozenset()
        names = [request.observation.user_id, name, *request.others]
        words = request.observation.text
        focus = self._focus(request)
        if focus and (keys := memory_words(focus, words, names)):
            return focus, keys
        keys = memory_words(request.stated, words, names)
        return (request.stated, keys) if keys else ((), keys)

    def _focus(self, request: PlanRequest) -> list[str]:
        return memory_focus(request.stated, request.relevance, self.cfg.memory_focus_margin,
                            self.cfg.memory_focus_floor)

    def _prepare(self, name: str, personality: Personality, request: PlanRequest
                 ) -> tuple[Behaviour, tuple[int, int, int], dict[str, Any], list[Message]]:
        """The personality's limits (max tokens, speech characters, actions), the schema and the prompt."""
        behaviour = behaviour_of(personality)
        max_tokens = self.token_budget(behaviour)
        max_chars = min(behaviour.max_chars, self.cfg.max_speech_chars)
        max_actions = min(self.cfg.max_actions, behaviour.max_motions + 2)
        # the coordinator chose this agent to answer: the model's grammar asks for at least one action
        schema = self.library.schema(max_actions=max_actions, max_chars=max_chars, min_actions=1)
        return (behaviour, (max_tokens, max_chars, max_actions), schema,
                self.messages(name, personality, request, max_tokens))

    def plan(
        self,
        name: str,
        personality: Personality,
        request: PlanRequest,
        review: Review | None = None,
        dispatch: Dispatch | None = None,
    ) -> Policy:
        """Returns a validated policy; never raises on model misbehaviour.

        With ``dispatch`` (and a backend that streams) each action is handed over as soon as it is
        written and valid, and the policy returned holds what was dispatched; see :meth:`_streamed`.
        Otherwise the reply is checked as a whole (:meth:`_whole`). Either way one loop
        (:meth:`_attempts`) retries a failed check within its budget.
        """
        if dispatch is not None and isinstance(self.chat, StreamingChat):
            request, notes = _placed(request, lambda done, a: dispatch(a))
            turn, messages = self._turn(name, personality, request, streamed=True)
            return self._attempts(turn, _Try(messages, opening=self._opening(turn)), notes,
                                  lambda state, allows: self._streamed(turn, state, allows, dispatch))
        request, notes = _placed(request, lambda done, a: _first_rejection(review, (*done, a)))
        turn, messages = self._turn(name, personality, request, streamed=False)
        return self._attempts(turn, _Try(messages), notes,
                              lambda state, allows: self._whole(turn, state, allows, review))

    def _turn(self, name: str, personality: Personality, request: PlanRequest, *, streamed: bool
              ) -> tuple[_Turn, list[Message]]:
        behaviour, (max_tokens, max_chars, max_actions), schema, messages = self._prepare(
            name, personality, request)
        recalled, keys = self._recalled(name, request)
        example = self.example(personality).reply
        # the gloss is an instruction: saying it back is an echo
        previous = [request.observation.text, example, *request.context, _gloss(request)]
        turn = _Turn(name, personality, request, behaviour, max_tokens, max_chars, max_actions, schema,
                     recalled, keys, previous, display_name(request.observation.user_id), streamed)
        return turn, messages

    def _attempts(self, turn: _Turn, state: _Try, errors: list[str],
                  attempt: Callable[[_Try, Allows], _Attempt]) -> Policy:
        """The retry loop: runs ``attempt`` until it passes its checks or its retry kind's budget is spent."""
        budget = {"format": self.cfg.retries, "character": self.cfg.regenerate_out_of_character, "twin": 1,
                  "refusal": 1 if state.opening else 0, "memory": 1}  # see budget_key

        def allows(retry: Retry) -> bool:
            return budget[budget_key(retry, budget)] > 0

        raws: list[str] = []
        while True:
            state.attempts += 1
            out = attempt(state, allows)
            if out.raw is not None and not (out.interrupted and raws and raws[-1] == out.raw):
                raws.append(out.raw)
            errors.extend(out.notes)
            if out.retry is not None:
                errors.extend(describe_retry(*out.retry))
                if allows(out.retry):
                    budget[budget_key(out.retry, budget)] -= 1
                    self._next_try(turn, state, out)
                    continue
            return Policy(turn.name, out.actions, state.attempts, fallback=out.failed, errors=tuple(errors),
                          raw="\n".join(raws))

    def _next_try(self, turn: _Turn, state: _Try, out: _Attempt) -> None:
        """Changes the messages, temperature, opening and bans of ``state`` for the retry ``out`` asks."""
        assert out.retry is not None and out.raw is not None
        kind, details = out.retry
        if kind == "memory":
            state.messages = remind(state.messages, turn.user, turn.recalled, self.cfg.memory_person)
            if state.opening and out.unused:
                # the unused reply is banned so that the same words cannot come back; the ban is
                # enforced greedily, also after a refusal's sampled retry
                state.avoid = [*state.avoid, out.unused]
                state.temperature = 0.0
            elif not turn.streamed:
                # no ban on this path (it needs a PrefillChat): sampled, so the same words are unlikely
                state.temperature = self.cfg.retry_temperature
        elif state.opening and details == ["echo"]:
            # shown its own cut reply, a model continues it; the n-gram ban keeps the copy out unseen
            state.messages = ask_again(state.messages, turn.name)
        else:
            state.messages = shown_its_reply(state.messages, out.raw, kind, details, turn.name)
        if kind == "character":
            # avoid is enforced greedily: once an echo set it, every later try stays greedy
            state.temperature = 0.0 if state.avoid else self.cfg.retry_temperature
        if state.opening and "refusal" in details:
            state.opening = SPEECH_OPENING + AFTER_REFUSAL
        if state.opening and "echo" in details:
            # sampling can write the copied line again word for word;
            # greedy with its word runs banned, it cannot
            request = turn.request
            state.avoid = [request.observation.text, turn.previous[1],
                           *spoken_lines([*request.context, *request.said_before])]
            state.temperature = 0.0

    def _whole(self, turn: _Turn, state: _Try, allows: Allows, review: Review | None) -> _Attempt:
        """One attempt at the whole policy: the reply, decoded and checked as a whole, then the twin."""
        placed, request = turn.request.requested, turn.request
        try:
            result = self.chat.chat(state.messages, schema=turn.schema, max_tokens=turn.max_tokens,
                                    temperature=state.temperature)
        except BackendError as exc:
            log.warning("%s: planner backend failed: %s", turn.name, exc)
            return _Attempt(placed, None, [f"backend: {exc}"], failed=True)
        text, limit = result.text, turn.behaviour.max_motions
        parsed, problems = self._decode(text, turn.max_actions, turn.max_chars)
        parsed, dropped = cap_motions(tuple(a for a in parsed if a not in placed),
                                      max(0, limit - len(placed)))
        notes = [f"{dropped} motion(s) beyond this personality's limit of {limit} dropped"] if dropped else []
        if problems:
            if not allows(Retry("format", problems)):
                log.warning("%s: no valid policy after %d attempts: %s", turn.name, state.attempts, problems)
            return _Attempt(placed, text, notes, Retry("format", problems), failed=True)
        cut = (action_without_cut_sentence(a, turn.max_chars) for a in parsed)
        kept = (drop_echoed_sentences(a, turn.previous, turn.user, request.observation.text, turn.keys,
                                      request.said_before) for a in cut if a is not None)
        parsed = tuple(respelt(a, request.stated, turn.keys, request.observation.text)
                       for a in kept if a is not None)
        speech = " ".join(str(a.params["text"]) for a in parsed if a.name == "speak")
        out_of_role = role_violations(speech, placed, turn.name)
        broken = character_violations(speech) + out_of_role
        if not speech and echoed(text):
            broken.append("echo")
        if broken and allows(Retry("character", broken)):
            return _Attempt(placed, text, notes, Retry("character", broken))
        if out_of_role:
            parsed = tuple(m for a in parsed if (m := speech_in_role(a, placed, turn.name)) is not None)
        actions = (*placed, *limit_speech(parsed, turn.behaviour.max_words))
        if broken:
            notes.append("out of character after regeneration, sentences removed: " + ", ".join(broken))
        if "echo" in broken:
            # a reply that only parrots the conversation says nothing; keep its motions
            actions = tuple(a for a in actions if a.name != "speak")
        if turn.keys and not uses_memory(speech, turn.keys):
            if allows(Retry("memory", ["memory"])):
                return _Attempt(actions, text, notes, Retry("memory", ["memory"]))
            notes.extend(describe_retry("memory", ["memory"]))
        rejected = review(actions) if review is not None and actions else []
        if rejected and allows(Retry("twin", rejected)):
            return _Attempt(actions, text, notes, Retry("twin", rejected))
        if rejected:
            notes.extend(describe_retry("twin", rejected))
            speech_only = (*placed, *(a for a in actions[len(placed):] if a.name not in MOTION_ACTIONS))
            log.warning("%s: twin rejected the replanned policy; keeping only speech", turn.name)
            return _Attempt(speech_only, text, notes, failed=True)
        return _Attempt(actions, text, notes)

    def _opening(self, turn: _Turn) -> str:
        """The speech-first opening of an answer from memory about the user alone (``planner.answer_lead``):
        the one recalled fact it is about, said to the user (``planner.fact_lead``; speech.fact_lead), else
        "You" (speech.answer_lead): the model then goes on speaking to the user, not as them."""
        opening = self.speech_opening()
        if not (opening and turn.keys and self.cfg.answer_lead):
            return opening
        words, request = turn.request.observation.text, turn.request
        names = [request.observation.user_id, turn.name, *request.others]
        focus = self._focus(request) if self.cfg.fact_lead else []
        lead = answer_opening(focus, turn.user, words, names, [*request.context, *request.said_before])
        return opening + json.dumps(lead, ensure_ascii=False)[1:-1]

    def speech_opening(self) -> str:
        """The opening the reply is continued from, or "" when it is generated as a whole.

        Only for a backend that can continue a given beginning, and only with the library's own
        ``speak`` action (``do`` then ``text``: the order the schema's grammar writes them in).
        """
        speak = self.library.specs.get("speak")
        if not (self.cfg.speech_first and isinstance(self.chat, PrefillChat) and speak is not None
                and list(speak.params) == ["text"]):
            return ""
        return SPEECH_OPENING

    def _streamed(self, turn: _Turn, state: _Try, allows: Allows, dispatch: Dispatch) -> _Attempt:
        """One streamed attempt: each action is dispatched as soon as it is complete and valid.

        Each action gets, one at a time, the checks the whole-policy path applies: the schema item,
        the personality's motion limit, echo and character checks, the word budget, and the twin
        (inside ``dispatch``). Until the first action is dispatched a failure asks for a retry as in
        :meth:`_whole`; after that nothing can be taken back, so a later failure drops only that
        action. Nothing that failed a check is ever dispatched.
        """
        request = turn.request
        checks = StreamChecks(self.library, turn.behaviour, turn.max_chars, turn.previous, dispatch, allows,
                              user=turn.user, memory_keys=turn.keys, stated=request.stated,
                              said_before=request.said_before, placed=request.requested, name=turn.name)
        # with the memory check on, the first speech is held until it is whole: it is what gets checked
        parser = PolicyStream(split_speech=not turn.keys, max_chars=turn.max_chars)
        retry: Retry | None = None
        stream = self._stream(turn, state)
        try:
            for chunk in stream:
                for piece in parser.feed(chunk):
                    if (retry := checks.offer(piece)) is not None:
                        break
                if retry is not None:
                    break
        except BackendError as exc:
            log.warning("%s: planner backend failed while streaming: %s", turn.name, exc)
            return _Attempt(checks.actions(), parser.text, [f"backend: {exc}"], failed=True, interrupted=True)
        finally:
            close = getattr(stream, "close", None)
            if close is not None:
                close()
        notes = list(checks.notes)
        if retry is None:
            # the whole reply is in: a truncated or invalid one, or speech that only echoed, is retried
            _, problems = self._decode(parser.text, turn.max_actions, turn.max_chars)
            if problems and checks.accepted:
                notes.extend(f"after the dispatched actions: {p}" for p in problems)
            elif problems:
                retry = Retry("format", problems)
            elif checks.echoed and not checks.accepted:
                retry = Retry("character", ["echo"])
        return _Attempt(checks.actions(), parser.text, notes, retry, failed=not checks.accepted,
                        unused=checks.unused)

    def _stream(self, turn: _Turn, state: _Try) -> Iterator[str]:
        """The reply's text as it is written: continued from the opening when there is one."""
        if state.opening:
            assert isinstance(self.chat, PrefillChat)
            extra: dict[str, Any] = {"avoid": state.avoid} if state.avoid else {}
            if state.temperature == 0.0 and (contrast := self.guided_contrast(turn.name, turn.personality,
                                                                               state.messages)):
                extra.update(contrast=contrast, guidance=self.cfg.persona_guidance)
            return self.chat.stream_after(state.opening, state.messages, schema=turn.schema,
                                          max_tokens=turn.max_tokens, temperature=state.temperature, **extra)
        assert isinstance(self.chat, StreamingChat)
        return self.chat.stream(state.messages, schema=turn.schema, max_tokens=turn.max_tokens,
                                temperature=state.temperature)

    def _decode(self, text: str, max_actions: int, max_chars: int) -> tuple[tuple[Action, ...], list[str]]:
        try:
            data = json.loads(text)
        except json.JSONDecodeError as exc:
            return (), [f"not valid JSON ({exc.msg} at character {exc.pos})"]
        return self.library.parse(data, max_actions=max_actions, max_chars=max_chars)


def _placed(request: PlanRequest, try_add: Callable[[Sequence[Action], Action], str | None]
            ) -> tuple[PlanRequest, list[str]]:
    """``request`` with its requested actions placed (or refused by the twin), and notes on the refused."""
    if not request.requested:
        return request, []
    placed, refused, notes = place(request.requested, try_add)
    return replace(request, requested=placed, refused=refused), notes


def _first_rejection(review: Review | None, actions: tuple[Action, ...]) -> str | None:
    """Why the twin refuses ``actions`` (None when it accepts them, or when there is no twin)."""
    if review is None:
        return None
    return "; ".join(review(actions)) or None


def _gloss(request: PlanRequest) -> str:
    """With memories recalled, what the user's first-person words refer to ("" without either)."""
    user = display_name(request.observation.user_id)
    if request.memories and FIRST_PERSON.search(request.observation.text or ""):
        return f"{user} means {user} by I, me and my, not you."
    return ""
