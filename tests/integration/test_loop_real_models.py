"""The conversation loop on real local models, the real embedder and the real PyBullet twin."""

from __future__ import annotations

import json

import pytest

from m2hri_edge.backends.base import ChatResult
from m2hri_edge.coordination.scoring import ScoreModel
from m2hri_edge.personality import character_violations
from m2hri_edge.scenario import load_scenario
from m2hri_edge.session import Components, build_session
from m2hri_edge.session_cli import open_runtime

from .conftest import REPO

pytestmark = [pytest.mark.model, pytest.mark.slow]


def test_scripted_six_turn_scenario_completes_with_valid_policies(
    ci_config, chat_135m, real_embedder, twin_library, tmp_path
):
    """Plumbing on the 135M model: every stage runs, the twin validates, the transcript is complete."""
    scenario = load_scenario(REPO / "scenarios" / "demo.yaml", {a.name for a in ci_config.agents})
    turns = scenario.sessions[0].turns
    assert len(turns) == 6
    transcript = tmp_path / "t.jsonl"
    session, cleanup = open_runtime(ci_config, transcript, echo=None,
                                    components=Components(chat_135m, real_embedder, twin_library))
    try:
        results = [session.turn(t.say, user_id="alex") for t in turns]
    finally:
        cleanup()
    for turn, result in zip(turns, results, strict=True):
        # the rule layer decides every turn of this script without a model
        assert set(result.decision.selected) == set(turn.expect), (turn.say, result.decision)
        for answer in result.answers:
            assert twin_library.validate(answer.policy.actions) == []
    recs = [json.loads(line) for line in transcript.read_text().splitlines()]
    assert sum(r["type"] == "user" for r in recs) == 6
    assert sum(r["type"] == "decision" for r in recs) == 6
    policies = [r for r in recs if r["type"] == "policy"]
    assert len(policies) == sum(len(t.expect) for t in turns)
    executed = [r for r in recs if r["type"] == "execution"]
    assert all(r["result"]["ok"] for r in executed)
    # every executed motion was validated by the twin first
    verdicts = [r for r in recs if r["type"] == "verdict"]
    motions = [r for r in executed if r["result"]["action"]["name"] != "speak"]
    assert len(verdicts) >= len(motions)


PHRASINGS = [
    ("Nova, what's your favourite colour?", "Nova"),
    ("Hey Nova, how are you?", "Nova"),
    ("Tell me a joke, Nova.", "Nova"),
    ("nova do you like music", "Nova"),
    ("Noah, can you wave?", "Nova"),
    ("Nover, what time is it?", "Nova"),
    ("Novah, do you like dogs?", "Nova"),
    ("Nowa, say hello", "Nova"),
    ("Nova, does Orion like pizza?", "Nova"),
    ("Thanks, Nova! What next?", "Nova"),
    ("Okay Nova, your turn to talk.", "Nova"),
    ("Nova please tell me about yourself", "Nova"),
    ("Orion, what's your favourite colour?", "Orion"),
    ("Hey Orion, how are you?", "Orion"),
    ("Tell me a joke, Orion.", "Orion"),
    ("orion do you like music", "Orion"),
    ("Orian, can you nod?", "Orion"),
    ("O'Ryan, what do you think?", "Orion"),
    ("Oreon, do you like cats?", "Orion"),
    ("Orrion, say something", "Orion"),
    ("Orion, is Nova right?", "Orion"),
    ("Excuse me Orion, a question.", "Orion"),
]


@pytest.fixture(scope="module")
def behaviour_session(ci_config, chat_05b, real_embedder, twin_library):
    session = build_session(ci_config, Components(chat_05b, real_embedder, twin_library))
    yield session
    session.close()


@pytest.mark.parametrize(("text", "robot"), PHRASINGS, ids=[p[0][:24] for p in PHRASINGS])
def test_addressing_one_robot_by_name_selects_only_that_robot(behaviour_session, text, robot):
    assert len(PHRASINGS) >= 20
    from m2hri_edge.types import Observation

    session = behaviour_session
    cands = [a.candidate(Observation(a.name, 1, "alex", text)) for a in session.agents.values()]
    decision = session.coordinator.decide(1, text, cands, session.working_memory)
    assert decision.selected == (robot,)


@pytest.mark.parametrize(("text", "robot"), [PHRASINGS[4], PHRASINGS[17]])
def test_named_robot_is_the_only_one_that_answers_in_a_full_turn(behaviour_session, text, robot):
    result = behaviour_session.turn(text, user_id="alex")
    assert result.decision.selected == (robot,)
    assert {a.agent for a in result.answers} == {robot}
    assert all(a.policy.attempts >= 1 for a in result.answers)


class GarbageCoordinatorChat:
    """The real model for planning; garbage whenever the coordinator asks who should answer."""

    def __init__(self, real):
        self.real = real
        self.probes = 0

    def count_tokens(self, text):
        return self.real.count_tokens(text)

    def chat(self, messages, *, schema=None, max_tokens=256, temperature=0.0, top_logprobs=0):
        if top_logprobs:
            self.probes += 1
            return ChatResult(text="}}}{{ 0.5 garbage", first_token_logprobs={"}}}": -0.01})
        return self.real.chat(messages, schema=schema, max_tokens=max_tokens, temperature=temperature)


def test_garbage_coordinator_reply_makes_nobody_answer_unless_named(
    ci_config, chat_05b, real_embedder, twin_library
):
    chat = GarbageCoordinatorChat(chat_05b)
    session = build_session(ci_config, Components(chat, real_embedder, twin_library))
    shipped = session.coordinator.model
    # weights that use the model's probability, so the coordinator must ask it
    session.coordinator.model = ScoreModel(shipped.respond | {"llm_respond": 2.0}, shipped.respond_bias,
                                           shipped.address | {"llm_share": 2.0}, shipped.tau)
    try:
        unnamed = session.turn("What should I cook for dinner tonight?", user_id="alex")
        assert chat.probes == 1 and unnamed.decision.rule == "fail_closed" and unnamed.answers == []
        named = session.turn("Orion, what should I cook for dinner tonight?", user_id="alex")
        assert named.decision.selected == ("Orion",) and [a.agent for a in named.answers] == ["Orion"]
    finally:
        session.close()


def test_the_two_agents_prompts_differ_by_exactly_their_personality(behaviour_session):
    from m2hri_edge.planning.prompt import system_prompt

    nova, orion = behaviour_session.agents["Nova"], behaviour_session.agents["Orion"]
    a = system_prompt("X", nova.personality, nova.capabilities, ["Y"])
    b = system_prompt("X", orion.personality, orion.capabilities, ["Y"])
    changed = [x for x, y in zip(a.splitlines(), b.splitlines(), strict=True) if x != y]
    assert changed and all(line.startswith(("Your character", "Show it", "Say at most")) for line in changed)
    # and with the personality swapped in, the prompts are identical
    assert system_prompt("X", orion.personality, nova.capabilities, ["Y"]) == b


# the paper's five study topics (one per trait), in the words a participant might use
PROBES = [
    "What's an unusual hobby you'd recommend to me?",
    "Should I study for my exam or go to the party tonight?",
    "How do you feel about meeting new people?",
    "I want to start a podcast about cooking. What do you think?",
    "My cat died last week.",
]


@pytest.mark.parametrize("agent", ["Nova", "Orion"])
def test_replies_stay_in_character_over_a_fixed_set_of_prompts(behaviour_session, agent):
    """Regeneration and scrubbing must leave no disclaimer, trait naming, refusal or list in what is said."""
    from m2hri_edge.planning.planner import PlanRequest
    from m2hri_edge.types import Observation

    a = behaviour_session.agents[agent]
    said, regenerated = [], 0
    for text in PROBES:
        policy = a.planner.plan(
            a.name, a.personality, PlanRequest(Observation(a.name, 1, "alex", text), (), "", ("X",))
        )
        regenerated += policy.attempts > 1
        said.append(policy.speech)
        assert character_violations(policy.speech) == [], policy
        assert len(policy.speech.split()) <= a.behaviour.max_words
    assert sum(bool(s) for s in said) >= len(PROBES) // 2, said


def test_coordinator_probe_reads_real_token_probabilities(chat_05b):
    from m2hri_edge.coordination.coordinator import _ANYONE, llm_probe

    probs = llm_probe(
        chat_05b, "Orion, what do you think?", ["Nova", "Orion"], ["User: hello", "Nova: Hi there!"]
    )
    assert set(probs) == {"Nova", "Orion", _ANYONE}
    assert all(0.0 <= p <= 1.0 + 1e-9 for p in probs.values())
    assert probs["Nova"] != probs["Orion"]  # a real distribution, not a typed 0.5


def test_streamed_text_equals_the_whole_reply_and_can_be_stopped_early(chat_05b, twin_library):
    from m2hri_edge.backends.base import Message

    msgs = [Message("system", "You are a robot. Reply as JSON."), Message("user", "Say hello and wave.")]
    schema = twin_library.schema(max_actions=3, min_actions=1)
    whole = chat_05b.chat(msgs, schema=schema, max_tokens=60).text
    pieces = list(chat_05b.stream(msgs, schema=schema, max_tokens=60))
    assert len(pieces) > 5 and "".join(pieces).strip() == whole
    stream = chat_05b.stream(msgs, schema=schema, max_tokens=60)
    next(stream)
    stream.close()  # the model lock is released: the next call does not hang
    assert chat_05b.count_tokens("hello") >= 1


def test_streaming_turn_dispatches_the_cue_and_speech_before_planning_ends(ci_config, chat_05b, real_embedder,
                                                                           twin_library, tmp_path):
    """The real 0.5B through the twin gate, the encrypted bridge and nao_client's twin."""
    transcript = tmp_path / "t.jsonl"
    session, cleanup = open_runtime(ci_config, transcript, echo=None,
                                    components=Components(chat_05b, real_embedder, twin_library))
    try:
        result = session.turn("Nova, tell me about your favourite music and why you like it.", user_id="alex")
    finally:
        cleanup()
    answer = result.answers[0]
    assert result.speakers == ("Nova",) and answer.cue
    assert result.timings["cue"] < result.timings["first_action"] <= result.timings["first_speech"]
    # the first action went out while the model was still writing the policy
    assert (
        answer.first_action_s < result.timings["coordinator"] + result.timings["perception"] + answer.plan_s
    )
    recs = [json.loads(line) for line in transcript.read_text().splitlines()]
    executed = [r for r in recs if r["type"] == "execution"]
    assert executed[0]["cue"] and all(r["result"]["ok"] for r in executed)
    assert [r["result"]["action"] for r in executed if not r["cue"]] == [
        a.to_dict() for a in answer.policy.actions
    ]


def test_between_turns_the_next_prompt_is_evaluated_ahead(ci_config, chat_05b, real_embedder, twin_library):
    """After a turn, each agent's next prompt prefix is in the KV cache: the next plan evaluates little."""
    import llama_cpp

    session = build_session(ci_config, Components(chat_05b, real_embedder, twin_library))
    try:
        session.turn("Orion, I love jazz and long walks.", user_id="alex")
        session._warm_pool.submit(lambda: None).result(timeout=120)  # the warm-ups have run
        ctx = chat_05b._llm._ctx.ctx
        llama_cpp.llama_perf_context_reset(ctx)
        result = session.turn("Nova, what do you think of that?", user_id="alex")
        evaluated = llama_cpp.llama_perf_context(ctx).n_p_eval
    finally:
        session.close()
    assert result.speakers == ("Nova",)
    prompt = chat_05b.count_tokens(session.agents["Nova"].planner.prompt_prefix(
        "Nova", session.agents["Nova"].personality, "alex", ["User: x"], ["Orion"])[0].content)
    # only the user's new words and the chat template were evaluated, not the system prompt and conversation
    assert evaluated < prompt / 4, (evaluated, prompt)


def test_replies_continued_from_the_speech_opening_fit_every_schema_the_planner_makes(chat_135m, chat_05b,
                                                                                        twin_library):
    """The grammar is walked over the opening for every personality's limits (a token it rejected would
    abort the process), and the 0.5B's continuation is a whole, valid, speech-first policy."""
    import jsonschema

    from m2hri_edge.config import Personality, PlannerConfig
    from m2hri_edge.planning.planner import AFTER_REFUSAL, SPEECH_OPENING, Planner, PlanRequest
    from m2hri_edge.planning.speech import ANSWER_LEAD
    from m2hri_edge.types import Observation

    request = PlanRequest(Observation("Nova", 1, "alex", "Do you like music?"), (), "", ("Orion",))
    # extraversion sets the reply's limits (speech length, motions, actions)
    traits = [Personality(openness=3, conscientiousness=3, extraversion=e, agreeableness=3, neuroticism=3)
              for e in (1, 3, 5)]
    for chat in (chat_135m, chat_05b):
        planner = Planner(chat, twin_library, PlannerConfig(), n_ctx=2048, max_tokens=200)
        assert planner.speech_opening() == SPEECH_OPENING
        for personality in traits if chat is chat_135m else traits[:1]:
            _, limits, schema, messages = planner._prepare("Nova", personality, request)
            tokens = 8 if chat is chat_135m else limits[0]
            for opening in (
                SPEECH_OPENING,
                SPEECH_OPENING + AFTER_REFUSAL,
                SPEECH_OPENING + ANSWER_LEAD,
            ):  # the first try, a refusal's retry, an answer about the user from memory
                text = "".join(chat.stream_after(opening, messages, schema=schema, max_tokens=tokens))
                assert text.startswith(opening) and len(text) > len(opening)
                # the opening's last word and the model's next are one space apart ("Well,  I" was written)
                assert "  " not in text[len(SPEECH_OPENING):len(opening) + 3], text
    reply = json.loads(text)  # the 0.5B's whole reply
    jsonschema.validate(reply, schema)
    assert reply["actions"][0]["do"] == "speak" and reply["actions"][0]["text"].strip()


def test_the_refusal_opening_ends_on_a_word_so_the_next_word_brings_its_own_space(chat_05b):
    """Begun "Well, " the models wrote "Well,  I" or "Well, iced" (their next token brings or lacks a
    space of its own); begun "Well,", "Well, I'm"."""
    from m2hri_edge.backends.base import Message
    from m2hri_edge.planning.planner import AFTER_REFUSAL, SPEECH_OPENING

    messages = [
        Message("system", "You are Nova, a robot. Reply in JSON."),
        Message("user", "Ines: What should we eat tonight?"),
    ]
    text = "".join(chat_05b.stream_after(SPEECH_OPENING + AFTER_REFUSAL, messages, max_tokens=4))[
        len(SPEECH_OPENING) :
    ]
    assert text.startswith(AFTER_REFUSAL + " ") and not text.startswith(AFTER_REFUSAL + "  "), text
