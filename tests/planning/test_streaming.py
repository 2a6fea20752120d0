"""Streaming: actions dispatched while the model still writes, never one that fails a check; the cue."""

from __future__ import annotations

import json
import threading
from types import SimpleNamespace

import pytest
from hypothesis import given
from hypothesis import strategies as st

from m2hri_edge.backends.fakes import HashEmbedder, ReplayChat, WarmingReplayChat
from m2hri_edge.config import Personality, PlannerConfig, config_from_dict
from m2hri_edge.execution.queue import ActionQueue
from m2hri_edge.planning.planner import Planner, PlanRequest
from m2hri_edge.planning.stream import Piece, PolicyStream
from m2hri_edge.session import Components, build_session
from m2hri_edge.types import Observation
from tests.helpers import policy, say, two_agents

NOVA = Personality(openness=4, conscientiousness=3, extraversion=5, agreeableness=4, neuroticism=2)
ORION = Personality(openness=2, conscientiousness=4, extraversion=1, agreeableness=2, neuroticism=3)
WAVE = {"do": "gesture", "name": "wave"}


def request(text="Do you like music?"):
    return PlanRequest(Observation("Nova", 1, "alex", text), (), "", ("Orion",))


def feed_all(text: str, size: int) -> list[Piece]:
    stream = PolicyStream()
    return [p for i in range(0, len(text), size) for p in stream.feed(text[i : i + size])]


# -- the incremental reader -------------------------------------------------------------------------


@given(st.integers(min_value=1, max_value=40))
def test_pieces_do_not_depend_on_how_the_text_is_cut(size):
    text = policy(WAVE, say('Hello there my friend! It is "great" to see you \\o/. Bye.'),
                  {"do": "head", "yaw_rad": 0.1, "pitch_rad": 0.0, "duration_s": 1.0})
    pieces = feed_all(text, size)
    assert pieces == [
        Piece(WAVE),
        Piece({"do": "speak", "text": "Hello there my friend!"}, partial=True),
        Piece({"do": "speak", "text": 'It is "great" to see you \\o/. Bye.'}),
        Piece({"do": "head", "yaw_rad": 0.1, "pitch_rad": 0.0, "duration_s": 1.0}),
    ]


def test_each_action_comes_out_as_soon_as_its_object_closes():
    stream = PolicyStream()
    text = policy(WAVE, say("Hi."))
    cut = text.index("}") + 1
    assert list(stream.feed(text[:cut])) == [Piece(WAVE)]
    assert list(stream.feed(text[cut:])) == [Piece({"do": "speak", "text": "Hi."})]


def test_a_short_first_sentence_waits_for_the_next_one():
    pieces = feed_all(policy(say("Oh. I see, that is lovely. Tell me more.")), 1)
    assert pieces[0] == Piece({"do": "speak", "text": "Oh. I see, that is lovely."}, partial=True)
    assert pieces[1] == Piece({"do": "speak", "text": "Tell me more."})


def test_a_two_word_first_sentence_goes_out_alone():
    pieces = feed_all(policy(say("Hello, Alex! It's nice to meet you too.")), 1)
    assert pieces == [Piece({"do": "speak", "text": "Hello, Alex!"}, partial=True),
                      Piece({"do": "speak", "text": "It's nice to meet you too."})]


@pytest.mark.parametrize(("text", "kept"), [
    ("I think painting is great. It", "I think painting is great."),  # cut at the cap: fragment dropped
    ("Painting is calm and slow and", "Painting is calm and slow"),  # one cut sentence: its whole words
    ("Short and unfinished", "Short and unfinished"),  # under the cap: never cut, kept as written
    ("Painting is lovely, really!", "Painting is lovely, really!"),  # at the cap but complete
])
def test_a_speech_cut_by_the_length_cap_loses_only_its_unfinished_sentence(text, kept):
    from m2hri_edge.planning.stream import without_cut_sentence

    cap = 27 if len(text) >= 27 else 40
    assert without_cut_sentence(text, cap) == kept


def test_the_stream_never_hands_out_the_fragment_the_cap_left():
    text = "I think learning to paint is a great way to grow. It"
    stream = PolicyStream(max_chars=len(text))
    pieces = [p for ch in policy(say(text), WAVE) for p in stream.feed(ch)]
    assert pieces == [
        Piece({"do": "speak", "text": "I think learning to paint is a great way to grow."}, partial=True),
        Piece(WAVE),
    ]
    cut_alone = PolicyStream(max_chars=9)
    assert list(cut_alone.feed(policy(say("Sure, I c")))) == [Piece({"do": "speak", "text": "Sure, I"})]
    assert list(PolicyStream().feed(policy(say("Sure, I c")))) == [
        Piece({"do": "speak", "text": "Sure, I c"})
    ]


def test_a_copied_sentence_and_the_caps_fragment_say_nothing_and_are_regenerated(library):
    """The second robot copied the first one's sentence and the length cap cut what followed."""
    nova = "I think learning to paint is a great way to express yourself."
    chat = CountingStream([policy(say(nova + " It")), policy(say("I would rather try clay."))])
    rec = Recorder(chat)
    planner = Planner(
        chat, library, PlannerConfig(max_speech_chars=len(nova) + 3), n_ctx=2048, max_tokens=200
    )
    req = PlanRequest(Observation("Orion", 1, "alex", "What do you both think?"),
                      ("User: What do you both think?", f"Nova: {nova}"), "", ("Nova",))
    p = planner.plan("Orion", ORION, req, dispatch=rec)
    assert [a.params["text"] for a in rec.accepted] == ["I would rather try clay."] and p.attempts == 2


def test_a_reply_cut_short_never_hands_out_the_unfinished_action():
    text = policy(WAVE, {"do": "head", "yaw_rad": 0.1, "pitch_rad": 0.0, "duration_s": 1.0})
    pieces = feed_all(text[: text.rindex("1.0")], 2)
    assert pieces == [Piece(WAVE)]


def test_text_that_is_not_a_policy_yields_nothing():
    assert feed_all("I would rather not write JSON {today}", 3) == []


# -- the planner, streaming -------------------------------------------------------------------------


class Recorder:
    """A dispatch target that accepts everything except the named gestures, and notes when it was called."""

    def __init__(self, chat, reject=()):
        self.chat = chat
        self.reject = set(reject)
        self.accepted = []
        self.chunks_seen = []

    def __call__(self, action):
        self.chunks_seen.append(self.chat.yielded)
        if action.params.get("name") in self.reject:
            return f"{action} rejected (balance)"
        self.accepted.append(action)
        return None


class CountingStream(ReplayChat):
    """ReplayChat that counts the pieces it has streamed so far."""

    def __init__(self, *a, **kw):
        super().__init__(*a, **kw)
        self.yielded = 0
        self.total = 0

    def stream(self, messages, **kw):
        pieces = list(super().stream(messages, **kw))
        self.total = len(pieces)
        self.yielded = 0
        for piece in pieces:
            self.yielded += 1
            yield piece


def make(chat, library):
    return Planner(chat, library, PlannerConfig(), n_ctx=2048, max_tokens=200)


def test_the_first_action_is_dispatched_long_before_the_reply_ends(library):
    chat = CountingStream(
        [policy(WAVE, say("Music is wonderful. I could listen to jazz all day long, really."))]
    )
    rec = Recorder(chat)
    p = make(chat, library).plan("Nova", NOVA, request(), dispatch=rec)
    assert [a.name for a in p.actions] == ["gesture", "speak", "speak"] and not p.fallback
    assert p.actions == tuple(rec.accepted)
    assert rec.chunks_seen[0] < chat.total / 2  # the wave went out within the first half of the text
    assert rec.chunks_seen[1] < chat.total * 0.75  # so did the first sentence, before the rest was written


def test_a_first_action_the_twin_rejects_is_replanned_and_nothing_of_it_runs(library):
    chat = CountingStream([policy({"do": "gesture", "name": "shrug"}, say("Sure thing, I love it.")),
                           policy(WAVE, say("Yes, music makes me happy."))])
    rec = Recorder(chat, reject={"shrug"})
    p = make(chat, library).plan("Nova", NOVA, request(), dispatch=rec)
    assert p.attempts == 2 and [a.name for a in rec.accepted] == ["gesture", "speak"]
    assert rec.accepted[0].params["name"] == "wave"
    assert "cannot do that safely" in chat.calls[1]["messages"][-1].content


def test_after_speech_has_gone_out_a_rejected_motion_is_only_dropped(library):
    chat = CountingStream([policy(say("Music is great for me."), {"do": "gesture", "name": "shrug"})])
    rec = Recorder(chat, reject={"shrug"})
    p = make(chat, library).plan("Nova", NOVA, request(), dispatch=rec)
    assert p.attempts == 1 and [a.name for a in p.actions] == ["speak"]
    assert any("twin:" in e and "shrug" in e for e in p.errors)


def test_out_of_character_speech_is_regenerated_before_anything_ran(library):
    chat = CountingStream(
        [policy(say("As an AI language model, I have no ears.")), policy(say("Drums are fun!"))]
    )
    rec = Recorder(chat)
    p = make(chat, library).plan("Nova", NOVA, request(), dispatch=rec)
    assert p.attempts == 2 and p.speech == "Drums are fun!"
    assert all("AI" not in str(a.params) for a in rec.accepted)


def test_after_dispatch_only_the_offending_sentence_is_removed(library):
    chat = CountingStream([policy(WAVE, say("I love drums. As an AI, I have no ears. Jazz is good."))])
    rec = Recorder(chat)
    p = make(chat, library).plan("Nova", NOVA, request(), dispatch=rec)
    assert p.attempts == 1 and "AI" not in p.speech and "drums" in p.speech and "Jazz" in p.speech


def test_invalid_items_are_retried_before_dispatch_and_never_run(library):
    chat = CountingStream([policy({"do": "head", "yaw_rad": 9, "pitch_rad": 0, "duration_s": 1}, say("Hi.")),
                           policy(say("Hello to you!"))])
    rec = Recorder(chat)
    p = make(chat, library).plan("Nova", NOVA, request(), dispatch=rec)
    assert p.attempts == 2 and [a.name for a in rec.accepted] == ["speak"]
    assert "out of range" in chat.calls[1]["messages"][-1].content


def test_a_truncated_reply_keeps_what_was_dispatched(library):
    full = policy(say("I really like music a lot."), WAVE)
    chat = CountingStream([full[: full.index('"wave"')]])
    rec = Recorder(chat)
    p = make(chat, library).plan("Nova", NOVA, request(), dispatch=rec)
    assert [a.name for a in p.actions] == ["speak"] and p.attempts == 1
    assert any("after the dispatched actions" in e for e in p.errors)


def test_motions_beyond_the_personality_limit_are_never_dispatched(library):
    chat = CountingStream([policy(WAVE, {"do": "gesture", "name": "nod"}, say("Hm. Fine, I suppose."))])
    rec = Recorder(chat)
    p = make(chat, library).plan("Orion", ORION, request(), dispatch=rec)
    assert [a.name for a in rec.accepted] == ["gesture", "speak"] and p.actions == tuple(rec.accepted)
    assert any("beyond this personality's limit" in e for e in p.errors)


def test_speech_first_continues_the_opening_and_speaks_before_any_motion(library):
    from m2hri_edge.backends.fakes import PrefillReplayChat
    from m2hri_edge.planning.planner import SPEECH_OPENING

    chat = PrefillReplayChat([policy(say("I do love music, jazz most of all."), WAVE)])
    rec = Recorder(SimpleNamespace(yielded=0))
    p = make(chat, library).plan("Nova", NOVA, request(), dispatch=rec)
    assert chat.prefilled == [SPEECH_OPENING]
    assert [a.name for a in p.actions] == ["speak", "gesture"] and p.actions == tuple(rec.accepted)
    assert not p.fallback and p.raw.startswith(SPEECH_OPENING)


def test_speech_first_retries_are_continued_from_the_opening_too(library):
    from m2hri_edge.backends.fakes import PrefillReplayChat
    from m2hri_edge.planning.planner import SPEECH_OPENING

    # the first reply only repeats the user's question: it is regenerated, again from the opening
    chat = PrefillReplayChat(
        [policy(say("Do you like music?")), policy(say("I love music, jazz above all."))]
    )
    p = make(chat, library).plan("Nova", NOVA, request(), dispatch=Recorder(SimpleNamespace(yielded=0)))
    assert chat.prefilled == [SPEECH_OPENING, SPEECH_OPENING] and p.attempts == 2
    assert [a.params["text"] for a in p.actions] == ["I love music, jazz above all."]
    # sampled, the 1.5B wrote the same echo again word for word: the retry is greedy with the lines it
    # copied from banned (the backend enforces "avoid"), the user's words and the context among them
    assert [c["temperature"] for c in chat.calls] == [0.0, 0.0]
    assert "avoid" not in chat.calls[0] or chat.calls[0]["avoid"] == []
    assert chat.calls[1]["avoid"][0] == "Do you like music?"
    # the echoed reply is not shown: shown a reply cut at the length cap, the 1.5B continued it
    first, second = chat.calls[0]["messages"], chat.calls[1]["messages"]
    assert [m.role for m in second] == [m.role for m in first]
    assert second[-1].content.startswith(first[-1].content) and "own words" in second[-1].content
    assert second[:-1] == first[:-1]


def test_an_echoed_first_speech_is_retried_before_the_gesture_after_it_goes_out(library):
    from m2hri_edge.backends.fakes import PrefillReplayChat

    # seen in the study: the whole line repeated the user, the gesture after it was dispatched, and
    # the robot only pointed, with no error noted
    chat = PrefillReplayChat([policy(say("I feel a bit nervous, but excited too!"), WAVE),
                              policy(say("Nerves mean it matters to you."), WAVE)])
    rec = Recorder(SimpleNamespace(yielded=0))
    p = make(chat, library).plan(
        "Nova", NOVA, request("I feel a bit nervous, but excited too!"), dispatch=rec
    )
    assert p.attempts == 2 and p.speech == "Nerves mean it matters to you."
    assert [a.name for a in rec.accepted] == ["speak", "gesture"]
    # with no regeneration left the gesture still goes out, and the echo is noted
    chat = PrefillReplayChat([policy(say("I feel a bit nervous, but excited too!"), WAVE)])
    planner = Planner(chat, library, PlannerConfig(regenerate_out_of_character=0), n_ctx=2048, max_tokens=200)
    p = planner.plan("Nova", NOVA, request("I feel a bit nervous, but excited too!"),
                     dispatch=Recorder(SimpleNamespace(yielded=0)))
    assert [a.name for a in p.actions] == ["gesture"] and any("echo" in e for e in p.errors)


def test_an_echo_of_the_other_robot_is_regenerated_without_copying_its_lines(library):
    from m2hri_edge.backends.fakes import PrefillReplayChat

    chat = PrefillReplayChat([policy(say("I would feel very sad and lost.")),
                              policy(say("Oh, that would break my heart."))])
    context = ("alex: How would you feel if that happened to you?", "Orion: I would feel very sad and lost.")
    req = PlanRequest(Observation("Nova", 2, "alex", "How would you feel if that happened to you?"), context,
                      others=("Orion",))
    p = make(chat, library).plan("Nova", NOVA, req, dispatch=Recorder(SimpleNamespace(yielded=0)))
    assert [a.params["text"] for a in p.actions] == ["Oh, that would break my heart."]
    # the other robot's line goes to the backend without its speaker label
    assert "I would feel very sad and lost." in chat.calls[1]["avoid"]
    assert not any(line.startswith("Orion:") for line in chat.calls[1]["avoid"])


def test_a_refusal_is_retried_from_the_opening_and_a_discourse_marker(library):
    from m2hri_edge.backends.fakes import PrefillReplayChat
    from m2hri_edge.planning.planner import AFTER_REFUSAL, SPEECH_OPENING

    chat = PrefillReplayChat([policy(say("I'm sorry, but I can't assist with that.")),
                              policy(say("Well, taxidermy sounds like a bold new skill."))])
    p = make(chat, library).plan("Nova", NOVA, request("I signed up for a taxidermy class."),
                                 dispatch=Recorder(SimpleNamespace(yielded=0)))
    assert chat.prefilled == [SPEECH_OPENING, SPEECH_OPENING + AFTER_REFUSAL]
    assert [a.params["text"] for a in p.actions] == ["Well, taxidermy sounds like a bold new skill."]
    assert "refusing" in chat.calls[1]["messages"][-1].content


def test_a_refusal_after_the_echo_regeneration_gets_one_more_try_and_stays_greedy(library):
    from m2hri_edge.backends.fakes import PrefillReplayChat
    from m2hri_edge.planning.planner import AFTER_REFUSAL, SPEECH_OPENING

    # seen in the 1.5B study runs: the echo's regeneration refused, and the robot only nodded
    chat = PrefillReplayChat([policy(say("Do you like music?")),
                              policy(say("I'm sorry, but I can't assist with that.")),
                              policy(say("Well, jazz is what I play most."))])
    p = make(chat, library).plan("Nova", NOVA, request(), dispatch=Recorder(SimpleNamespace(yielded=0)))
    assert p.attempts == 3 and not p.fallback
    assert [a.params["text"] for a in p.actions] == ["Well, jazz is what I play most."]
    assert chat.prefilled == [SPEECH_OPENING, SPEECH_OPENING, SPEECH_OPENING + AFTER_REFUSAL]
    # the lines to avoid are kept, and avoid is only enforced greedily
    assert [c["temperature"] for c in chat.calls] == [0.0, 0.0, 0.0]
    assert chat.calls[2]["avoid"][0] == "Do you like music?"


def test_a_second_refusal_is_not_retried_again(library):
    from m2hri_edge.backends.fakes import PrefillReplayChat

    refusal = "I'm sorry, but I can't assist with that."
    chat = PrefillReplayChat(
        [
            policy(say(refusal)),
            policy(say("Well, " + refusal)),
            policy(say("Well, " + refusal)),
            policy(say("Well, never reached.")),
        ]
    )
    p = make(chat, library).plan("Nova", NOVA, request("I signed up for a taxidermy class."),
                                 dispatch=Recorder(SimpleNamespace(yielded=0)))
    # one character regeneration, then one more for the refusal, then the planner gives up
    assert p.attempts == 3 and not any(a.name == "speak" for a in p.actions)


def test_speech_first_off_or_without_a_prefill_backend_generates_the_whole_reply(library):
    from m2hri_edge.backends.fakes import PrefillReplayChat

    chat = PrefillReplayChat([policy(WAVE, say("Hello there, friend."))])
    planner = Planner(chat, library, PlannerConfig(speech_first=False), n_ctx=2048, max_tokens=200)
    p = planner.plan("Nova", NOVA, request(), dispatch=Recorder(SimpleNamespace(yielded=0)))
    assert chat.prefilled == [] and [a.name for a in p.actions] == ["gesture", "speak"]
    assert make(ReplayChat(), library).speech_opening() == ""


def test_a_backend_without_streaming_plans_the_whole_policy(library):
    class Plain:
        def __init__(self):
            self.inner = ReplayChat([policy(WAVE, say("Hello!"))])

        def chat(self, messages, **kw):
            return self.inner.chat(messages, **kw)

        def count_tokens(self, text):
            return self.inner.count_tokens(text)

    dispatched = []
    p = make(Plain(), library).plan("Nova", NOVA, request(), dispatch=dispatched.append)
    assert [a.name for a in p.actions] == ["gesture", "speak"] and dispatched == []


# -- the session: cue, order, failures --------------------------------------------------------------


def reply(messages, schema):
    name = messages[0].content.split(",", 1)[0].removeprefix("You are ")
    return policy(WAVE, say(f"{name} speaking here. Nice to meet you today."))


def session_with(library, executor=None, **sections):
    cfg = config_from_dict(two_agents(**sections), "test")
    return build_session(
        cfg, Components(ReplayChat(responder=reply), HashEmbedder(), library), executor=executor
    )


def test_the_cue_runs_first_and_fits_the_personality(library):
    s = session_with(library)
    r = s.turn("Nova, hello")
    names = [(agent, a.name, dict(a.params)) for agent, a in s.executor.log]
    assert names[0] == ("Nova", "speak", {"text": "Ooh!"})  # extraversion 5: a filler
    assert r.answers[0].cue and r.timings["cue"] < r.timings["first_action"]
    r = s.turn("Orion, hello")
    assert s.executor.log[len(names)][1].name == "gesture"  # extraversion 1: a nod
    assert s.executor.log[len(names)][1].params["name"] == "nod"
    assert "Ooh!" not in " ".join(s.working_memory.lines())  # the cue is not part of the conversation
    # the fillers are taken in turn: the same "Ooh!" on every turn would sound canned
    fillers = [s.turn("Nova, and then?").answers[0].cue[0].params["text"] for _ in range(4)]
    assert fillers[0] != "Ooh!" and len(set(fillers)) == 4 and all(f.endswith("!") for f in fillers)
    s.close()


def test_first_speech_is_timed_without_streaming_too(library):
    s = session_with(library, planner={"stream": False})
    r = s.turn("Nova, hello")
    assert 0 < r.timings["first_action"] <= r.timings["first_speech"] <= r.timings["total"]
    s.close()


def test_no_cue_when_switched_off_or_nobody_answers(library):
    s = session_with(library, session={"turn_cue": False})
    r = s.turn("Nova, hello")
    assert r.answers[0].cue == () and "cue" not in r.timings
    s.close()
    s = session_with(library)
    r = s.turn("")
    assert r.answers == [] and s.executor.log == []
    s.close()


def test_both_robots_actions_run_in_order_never_interleaved(library):
    s = session_with(library)
    r = s.turn("What do you both think?")
    agents = [agent for agent, _ in s.executor.log]
    first, second = r.speakers
    assert agents == [first] * agents.count(first) + [second] * agents.count(second)
    assert r.timings["first_speech"] <= r.timings["total"]
    s.close()


def test_a_failed_action_stops_the_rest_of_that_robots_turn(library):
    class FailsGestures:
        def __init__(self):
            self.log = []

        def execute(self, agent, action):
            self.log.append((agent, action))
            ok = action.name != "gesture" or action.params["name"] == "nod"
            return SimpleNamespace(ok=ok, duration_s=0.0, detail="" if ok else "motor fault",
                                   to_dict=lambda: {"ok": ok})

        def execute_approved(self, agent, action, approval):
            return self.execute(agent, action)

        def stop(self):
            pass

    ex = FailsGestures()
    s = session_with(library, executor=ex)
    r = s.turn("Orion, hello")
    assert [a.name for _, a in ex.log] == ["gesture", "gesture"]  # the nod cue, then the failed wave
    assert len(r.answers[0].results) == 1 and not r.answers[0].results[0].ok
    s.close()


@pytest.mark.parametrize("concurrent", [True, False])
def test_recall_beside_the_coordinator_gives_the_same_turn(library, concurrent):
    s = session_with(library, session={"concurrent_recall": concurrent})
    r = s.turn("Nova, hello")
    assert r.speakers == ("Nova",) and "retrieval" in r.timings
    s.close()


def test_the_action_queue_runs_jobs_in_order_and_can_be_cleared():
    q = ActionQueue()
    gate, started = threading.Event(), threading.Event()
    out = []
    q.submit(lambda: (started.set(), gate.wait(5), out.append(1)))
    assert started.wait(5)
    for i in (2, 3):
        q.submit(lambda i=i: out.append(i))
    assert q.clear() == 2
    q.submit(lambda: out.append(4))
    gate.set()
    q.join()
    assert out == [1, 4]
    q.close()


def test_streamed_policies_are_logged_like_planned_ones(library, tmp_path):
    cfg = config_from_dict(two_agents(), "test")
    s = build_session(cfg, Components(ReplayChat(responder=reply), HashEmbedder(), library),
                      transcript_path=tmp_path / "t.jsonl")
    s.turn("Nova, hello")
    s.close()
    kinds = [json.loads(line)["type"] for line in (tmp_path / "t.jsonl").read_text().splitlines()]
    assert kinds.count("cue") == 1 and kinds.count("policy") == 1 and kinds.count("execution") == 4


def test_stop_drops_queued_actions_and_stops_the_robots(library):
    s = session_with(library)
    hold, started = threading.Event(), threading.Event()
    s.actions.submit(lambda: (started.set(), hold.wait(5)))
    s.actions.submit(lambda: s.executor.log.append(("Nova", "should never run")))
    s.actions.submit(lambda: None)
    assert started.wait(5)
    assert s.stop() == 2 and s.executor.stopped == 1
    hold.set()
    s.actions.join()
    assert ("Nova", "should never run") not in s.executor.log
    s.close()


def test_ready_waits_for_the_system_prompts_to_be_evaluated(library):
    chat = WarmingReplayChat([policy(say("Hello there, friend."))], release=threading.Event())
    session = build_session(config_from_dict(two_agents(), "t"), Components(chat, HashEmbedder(), library))
    try:
        assert session.ready(timeout=0.05) is False  # still evaluating
        chat.release.set()
        assert session.ready(timeout=10) is True
        assert [m[0].content.split(",")[0] for m in chat.warmed] == ["You are Nova", "You are Orion"]
    finally:
        session.close()


def test_a_robot_taking_the_users_introduction_as_its_own_is_regenerated(library):
    from m2hri_edge.backends.fakes import PrefillReplayChat

    chat = PrefillReplayChat(
        [policy(say("I'm Priya.")), policy(say("Nice to meet you, Priya! Study first."))]
    )
    req = PlanRequest(Observation("Nova", 1, "priya", "Nova, Orion, I'm Priya. Study or party?"), (),
                      others=("Orion",))
    p = make(chat, library).plan("Nova", NOVA, req, dispatch=Recorder(SimpleNamespace(yielded=0)))
    assert p.speech == "Nice to meet you, Priya! Study first."
    assert p.attempts == 2 and any("echo" in e for e in p.errors)


def test_only_the_sentence_claiming_the_users_name_is_dropped():
    from m2hri_edge.planning.speech import claims_name, drop_echoed_sentences
    from m2hri_edge.types import Action

    kept = drop_echoed_sentences(Action("speak", {"text": "I'm Diego. Study tonight, party on Friday."}), [],
                                 "Diego")
    assert kept.params["text"] == "Study tonight, party on Friday."
    assert claims_name("Hi, I am Diego!", "Diego") and claims_name("my name is diego", "Diego")
    assert not claims_name("I'm glad, Diego.", "Diego") and not claims_name("I'm Nova.", "Diego")
    assert not claims_name("I'm Diego.", "")


def test_a_robot_telling_the_users_loss_as_its_own_is_regenerated(library):
    from m2hri_edge.backends.fakes import PrefillReplayChat
    from m2hri_edge.planning.speech import claims_users_own

    told = "Hi Nova and Orion, I'm Ruth. My cat died yesterday. I had it for three years."
    chat = PrefillReplayChat([policy(say("Oh no, my cat passed away yesterday.")),
                              policy(say("Oh no, I'm so sorry about your cat. My worry is you feel alone."))])
    req = PlanRequest(Observation("Nova", 1, "ruth", told), (), others=("Orion",))
    p = make(chat, library).plan("Nova", NOVA, req, dispatch=Recorder(SimpleNamespace(yielded=0)))
    assert p.speech == "Oh no, I'm so sorry about your cat. My worry is you feel alone."
    assert p.attempts == 2 and any("echo" in e for e in p.errors)
    assert claims_users_own("It was my best friend, my cat.", told)
    # the robot's own name and favourites, and the user's questions, are not the user's story
    assert not claims_users_own("My name is Nova.", "Hi, my name is Ruth.")
    assert not claims_users_own("My favourite colour is teal.", "My favourite colour is blue.")
    assert not claims_users_own("I like chess in my free time.", "What do I like to do in my free time?")


def test_a_later_sentence_over_the_word_budget_is_dropped_not_cut(library):
    from m2hri_edge.backends.fakes import PrefillReplayChat

    first = "I think we could start by looking at the routes that are most popular with riders."  # 16 words
    second = "We could also consider the frequency of the buses and the time of day they run."  # 16 words
    chat = PrefillReplayChat([policy(say(f"{first} {second}"))])
    quiet = Personality(3, 3, 2, 3, 3)  # 22 words per reply
    p = make(chat, library).plan("Orion", quiet, request(), dispatch=Recorder(SimpleNamespace(yielded=0)))
    assert p.speech == first
