"""The planner: validated policies, one retry with the
errors fed back, safe fallback, character, twin replans."""

from __future__ import annotations

from m2hri_edge.backends.fakes import ReplayChat
from m2hri_edge.config import Personality, PlannerConfig
from m2hri_edge.planning.planner import Planner, PlanRequest
from m2hri_edge.planning.prompt import MEMORY_RULE, system_prompt
from m2hri_edge.planning.speech import is_echo
from m2hri_edge.types import Observation
from tests.helpers import policy, say

NOVA = Personality(openness=4, conscientiousness=3, extraversion=5, agreeableness=4, neuroticism=2)
ORION = Personality(openness=2, conscientiousness=4, extraversion=1, agreeableness=2, neuroticism=3)


def request(text="Do you like music?", context=()):
    return PlanRequest(Observation("Nova", 1, "alex", text), tuple(context), "", ("Orion",))


def make(chat, library, n_ctx=2048, **cfg):
    return Planner(chat, library, PlannerConfig(**cfg), n_ctx=n_ctx, max_tokens=200)


def test_valid_policy_is_executed_in_order(library):
    chat = ReplayChat([policy({"do": "gesture", "name": "wave"}, say("Hello there, friend!"))])
    p = make(chat, library).plan("Nova", NOVA, request())
    assert [a.name for a in p.actions] == ["gesture", "speak"]
    assert not p.fallback and p.attempts == 1
    # the schema given to the model is the library's, limited by personality
    schema = chat.calls[0]["schema"]
    assert schema["properties"]["actions"]["maxItems"] <= 5


def test_invalid_reply_is_retried_once_with_the_error(library):
    chat = ReplayChat([policy({"do": "dance"}), policy(say("Sure, I love music!"))])
    p = make(chat, library).plan("Nova", NOVA, request())
    assert p.speech == "Sure, I love music!" and p.attempts == 2 and not p.fallback
    feedback = chat.calls[1]["messages"][-1].content
    assert "unknown action 'dance', should be one of: speak" in feedback


def test_garbage_twice_gives_the_safe_fallback(library):
    chat = ReplayChat(
        ["not json at all", '{"actions": [{"do": "walk_to", "x_m": 99, "y_m": 0, "theta_rad": 0}]}']
    )
    p = make(chat, library).plan("Nova", NOVA, request())
    assert p.actions == () and p.fallback and p.attempts == 2
    assert any("not valid JSON" in e for e in p.errors) and any("out of range" in e for e in p.errors)


def test_partial_policy_is_never_executed(library):
    chat = ReplayChat([policy(say("hi"), {"do": "head", "yaw_rad": 9, "pitch_rad": 0, "duration_s": 1})] * 2)
    p = make(chat, library).plan("Nova", NOVA, request())
    assert p.actions == () and p.fallback


def test_out_of_character_reply_is_regenerated_then_scrubbed(library):
    chat = ReplayChat([policy(say("As an AI language model, I do not listen to music.")),
                       policy(say("As an AI I have no taste. But drums are fun!"))])
    p = make(chat, library).plan("Nova", NOVA, request())
    assert p.attempts == 2
    assert "Stay in character" in chat.calls[1]["messages"][-1].content
    assert [c["temperature"] for c in chat.calls] == [0.0, PlannerConfig().retry_temperature]
    assert p.speech == "But drums are fun!"
    assert any("out of character" in e for e in p.errors)


def test_echo_of_the_user_is_not_said(library):
    chat = ReplayChat(
        [
            policy(say("Do you like music?")),
            policy({"do": "gesture", "name": "nod"}, say("Do you like music?")),
        ]
    )
    p = make(chat, library).plan("Nova", NOVA, request())
    assert p.speech == "" and [a.name for a in p.actions] == ["gesture"]
    assert is_echo("what do you both think about painting", ["User: What do you both think about painting?"])
    assert not is_echo("I think painting is fun", ["What do you both think about painting?"])


def test_low_extraversion_gets_a_tighter_length_limit(library):
    chat = ReplayChat([policy(say("Fine."))] * 2)
    planner = make(chat, library)
    planner.plan("Nova", NOVA, request())
    planner.plan("Orion", ORION, request())
    nova_max = chat.calls[0]["schema"]["properties"]["actions"]["items"]["anyOf"][0]["properties"]["text"][
        "maxLength"
    ]
    orion_max = chat.calls[1]["schema"]["properties"]["actions"]["items"]["anyOf"][0]["properties"]["text"][
        "maxLength"
    ]
    assert orion_max < nova_max
    assert chat.calls[1]["max_tokens"] < chat.calls[0]["max_tokens"]


def test_long_speech_is_cut_to_the_word_limit(library):
    words = " ".join(["ok"] * 9)  # short words: within the character limit, over the word limit
    chat = ReplayChat([policy(say(f"{words}. {words}."))])
    p = make(chat, library).plan("Orion", ORION, request())
    assert 0 < len(p.speech.split()) <= 14


def test_twin_rejection_replans_once_then_keeps_only_speech(library):
    chat = ReplayChat(
        [
            policy({"do": "gesture", "name": "wave"}, say("Hi!")),
            policy({"do": "gesture", "name": "shrug"}, say("Hello!")),
        ]
    )
    seen = []

    def review(actions):
        seen.append(actions)
        return [f"{a} rejected (balance)" for a in actions if a.name == "gesture"]

    p = make(chat, library).plan("Nova", NOVA, request(), review)
    assert len(seen) == 2 and p.fallback
    assert [a.name for a in p.actions] == ["speak"] and p.speech == "Hello!"
    assert "cannot do that safely" in chat.calls[1]["messages"][-1].content


def test_prompt_too_long_drops_oldest_working_memory_first(library):
    context = [f"User: line number {i} " + "blah " * 30 for i in range(40)]
    chat = ReplayChat([policy(say("Okay then."))])
    planner = make(chat, library, n_ctx=1200)
    msgs = planner.messages("Nova", NOVA, request(context=context), max_tokens=100)
    total = sum(chat.count_tokens(m.content) for m in msgs)
    assert total <= 1200 - 100
    assert "line number 39" in msgs[1].content and "line number 0 " not in msgs[1].content
    assert planner.plan("Nova", NOVA, request(context=context)).speech == "Okay then."


def test_prompts_of_two_agents_differ_by_exactly_their_personality(library):
    a = system_prompt("Nova", NOVA, library, ["Orion"])
    b = system_prompt("Nova", ORION, library, ["Orion"])
    diff = [(x, y) for x, y in zip(a.splitlines(), b.splitlines(), strict=True) if x != y]
    assert diff and all(x.startswith(("Your character", "Show it", "Say at most")) for x, _ in diff)


def test_first_person_words_get_a_gloss_only_when_memories_came_with_them(library):
    planner = make(ReplayChat([]), library)
    asked = PlanRequest(Observation("Nova", 1, "ruth", "What do I like to do in my free time?"), (),
                        "- (fact) Ruth spends most weekends on chess", ("Orion",))
    prompt = planner.messages("Nova", NOVA, asked, 100)[-1].content
    assert prompt.endswith(
        "What do I like to do in my free time?\n(Ruth means Ruth by I, me and my, not you.)"
    )
    no_memories = PlanRequest(asked.observation, (), "", ("Orion",))
    assert (
        planner.messages("Nova", NOVA, no_memories, 100)[-1].content
        == "What do I like to do in my free time?"
    )
    about_you = PlanRequest(
        Observation("Nova", 1, "ruth", "Do you like chess?"), (), asked.memories, ("Orion",)
    )
    assert planner.messages("Nova", NOVA, about_you, 100)[-1].content.endswith("\n\nDo you like chess?")


def test_only_agents_with_long_term_memory_are_told_to_answer_from_it(library):
    assert MEMORY_RULE not in system_prompt("Nova", NOVA, library, ["Orion"])
    assert system_prompt("Nova", NOVA, library, ["Orion"], remembers=True).endswith(MEMORY_RULE)
    planner = Planner(ReplayChat(), library, PlannerConfig(), n_ctx=2048, max_tokens=200, remembers=True)
    full = planner.messages("Nova", NOVA, request(), 100)
    assert MEMORY_RULE in full[0].content
    assert planner.prompt_prefix("Nova", NOVA, "alex", [], ("Orion",)) == full[:1]  # pre-evaluated as sent


def test_backend_failure_is_a_fallback_not_a_crash(library):
    chat = ReplayChat([])  # raises BackendError on the first call
    p = make(chat, library).plan("Nova", NOVA, request())
    assert p.fallback and p.actions == () and "backend" in p.errors[0]


def test_copying_the_prompt_example_counts_as_an_echo(library):
    from m2hri_edge.planning.prompt import EXAMPLE_REPLY

    chat = ReplayChat([policy(say(EXAMPLE_REPLY)), policy(say("Jazz is lovely on rainy days."))])
    p = make(chat, library).plan("Nova", NOVA, request("Any plans today?"))
    assert p.speech == "Jazz is lovely on rainy days." and p.attempts == 2


def test_a_voiced_example_answers_in_the_robots_own_voice_and_copying_it_is_an_echo(library):
    from m2hri_edge.config import Personality
    from m2hri_edge.personality import NEUTRAL_REPLY, VOICED_EXAMPLE_USER, voiced_reply

    neutral = {
        t: 3 for t in ("openness", "conscientiousness", "extraversion", "agreeableness", "neuroticism")
    }
    blunt, warm = (
        Personality(**{**neutral, "agreeableness": 1}),
        Personality(**{**neutral, "agreeableness": 5}),
    )
    assert voiced_reply(blunt).startswith("Honestly") and voiced_reply(warm).startswith("What a lovely idea")
    assert voiced_reply(Personality(**neutral)) == NEUTRAL_REPLY
    # the most pronounced trait speaks: extraversion 5 beats agreeableness 4
    assert voiced_reply(Personality(**{**neutral, "extraversion": 5, "agreeableness": 4})).startswith(
        "Yellow, how"
    )
    voiced = Planner(ReplayChat(), library, PlannerConfig(voiced_example=True), n_ctx=2048, max_tokens=200)
    prompt = voiced.messages("Orion", blunt, request(), 100)[0].content
    assert f'the user says "{VOICED_EXAMPLE_USER}"' in prompt and voiced_reply(blunt) in prompt
    assert "how lovely" not in prompt
    assert voiced.prompt_prefix("Orion", blunt, "alex", (), request().others)[0].content == prompt
    # off (the default): one greeting for every robot
    default = make(ReplayChat(), library).messages("Orion", blunt, request(), 100)[0].content
    assert 'the user says "Hello!"' in default and "how lovely" in default
    chat = ReplayChat([policy(say(voiced_reply(blunt))), policy(say("Jazz, mostly. Why?"))])
    voiced.chat = chat
    p = voiced.plan("Orion", blunt, request("Any plans today?"))
    assert p.speech == "Jazz, mostly. Why?" and p.attempts == 2


def test_echoed_sentences_are_dropped_and_the_answer_kept(library):
    chat = ReplayChat([policy(say("My cat died last week. Oh no, I am so sorry, that is awful."))])
    p = make(chat, library).plan("Nova", NOVA, request("My cat died last week."))
    assert p.speech == "Oh no, I am so sorry, that is awful." and p.attempts == 1


def test_the_users_words_end_the_prompt_unquoted(library):
    planner = make(ReplayChat([]), library)
    msgs = planner.messages(
        "Nova", NOVA, request("Do you like rain?", context=["User: hi", "Nova: hello"]), 100
    )
    assert [m.role for m in msgs] == ["system", "user"]
    assert (
        msgs[-1].content.endswith("\n\nDo you like rain?") and '"Do you like rain?"' not in msgs[-1].content
    )
    assert "Conversation so far:\nUser: hi\nNova: hello" in msgs[1].content
    assert planner.messages("Nova", NOVA, request("Hi!"), 100)[-1].content == "Hi!"


def test_the_users_line_is_not_said_twice_when_it_ends_the_conversation(library):
    planner = make(ReplayChat([]), library)
    context = ["User: hi", "Nova: hello", "User: Do you like rain?"]
    prompt = planner.messages("Nova", NOVA, request("Do you like rain?", context=context), 100)[-1].content
    assert prompt.count("Do you like rain?") == 1 and prompt.endswith("Nova: hello)\n\nDo you like rain?")
    # the second robot of a turn still sees the user's line before the first robot's answer
    later = planner.messages(
        "Orion", NOVA, request("Do you like rain?", context=[*context, "Nova: I do."]), 100
    )
    assert "User: Do you like rain?\nNova: I do.)\n\nDo you like rain?" in later[-1].content


def test_motions_beyond_the_personality_limit_are_dropped_in_order(library):
    chat = ReplayChat(
        [policy({"do": "gesture", "name": "wave"}, say("Hi."), {"do": "gesture", "name": "nod"})]
    )
    p = make(chat, library).plan("Orion", ORION, request())  # extraversion 1: one motion per reply
    assert [str(a) for a in p.actions] == ["gesture(name='wave')", "speak(text='Hi.')"] and p.attempts == 1
    assert any("beyond this personality's limit" in e for e in p.errors)
    assert chat.calls[0]["schema"]["properties"]["actions"]["minItems"] == 1


def test_the_word_limit_holds_across_speak_actions_and_nothing_is_said_twice(library):
    chat = ReplayChat(
        [
            policy(
                say("I like parks and long quiet walks."),
                say("I like parks and long quiet walks."),
                say("I also like zoos and beaches and museums and many other places."),
            )
        ]
    )
    p = make(chat, library).plan("Orion", ORION, request())  # at most 14 words
    texts = [a.params["text"] for a in p.actions if a.name == "speak"]
    assert texts[0] == "I like parks and long quiet walks." and len(set(texts)) == len(texts)
    assert len(p.speech.split()) <= 14


def test_a_copied_sentence_inside_a_longer_line_is_dropped(library):
    context = ["User: What about painting?", "Orion: Alex, you know how to paint? It is a calm, slow hobby."]
    chat = ReplayChat([policy(say("Alex, you know how to paint? I would rather sculpt clay."),
                              say("Alex, do you know how to paint? Yes."))])
    p = make(chat, library).plan("Nova", NOVA, request("What about painting?", context=context))
    assert p.speech == "I would rather sculpt clay. Yes."


def test_the_prompt_prefix_is_how_the_next_prompt_begins(library):
    planner = make(ReplayChat(), library)
    context = ["User: I like jazz.", "Nova: Jazz is lovely!"]
    for memories, seen in (("", ""), ("- the user likes teal", ""), ("", "a person in front of you")):
        req = PlanRequest(Observation("Nova", 2, "alex", "And you, Nova?", notes=(seen,) if seen else ()),
                          tuple(context), memories, ("Orion",))
        full = planner.messages("Nova", NOVA, req, 100)
        prefix = planner.prompt_prefix("Nova", NOVA, "alex", context, ("Orion",))
        assert prefix[0] == full[0] and full[1].content.startswith(prefix[1].content)
    first = planner.prompt_prefix("Nova", NOVA, "alex", [], ("Orion",))
    assert first == planner.messages("Nova", NOVA, request(), 100)[:1]


def test_the_style_rules_open_each_turns_message_and_stay_in_the_prefix(library):
    from m2hri_edge.personality import style_rules

    context = ["alex: I like jazz.", "Orion: Jazz is fine."]
    req = PlanRequest(Observation("Nova", 2, "alex", "And you, Nova?"), tuple(context), "", ("Orion",))
    on, off = make(ReplayChat(), library), make(ReplayChat(), library, persona_reminder=False)
    message = on.messages("Nova", NOVA, req, 100)[-1].content
    assert message.startswith(f"(As Nova: {style_rules(NOVA)}\nYou are talking with Alex.")
    assert "use exclamation marks" in message  # NOVA is at 5 on extraversion
    # the next prompt's pre-evaluated beginning holds it too
    assert message.startswith(on.prompt_prefix("Nova", NOVA, "alex", context, ("Orion",))[1].content)
    assert off.messages("Nova", NOVA, req, 100)[-1].content.startswith("(You are talking with Alex.")
    # a robot with every trait at 3 has no rules to repeat
    neutral = on.messages("Nova", Personality(3, 3, 3, 3, 3), req, 100)[-1].content
    assert neutral.startswith("(You are talking with Alex.") and style_rules(Personality(3, 3, 3, 3, 3)) == ""
