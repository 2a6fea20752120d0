"""The planner's memory check: a reply to a question about the user must use what was recalled about them."""

from __future__ import annotations

import pytest

from m2hri_edge.backends.fakes import HashEmbedder, PrefillReplayChat, ReplayChat
from m2hri_edge.config import Personality, PlannerConfig, config_from_dict
from m2hri_edge.memory.records import MemoryHit, user_statements
from m2hri_edge.perspective import asks_about_user
from m2hri_edge.planning.planner import Planner, PlanRequest
from m2hri_edge.planning.speech import memory_words, respell, uses_memory
from m2hri_edge.session import Components, build_session
from m2hri_edge.types import Observation
from tests.helpers import policy, say, two_agents

NOVA = Personality(openness=4, conscientiousness=3, extraversion=5, agreeableness=4, neuroticism=2)
WAVE = {"do": "gesture", "name": "wave"}
RAMEN = ("Ines's favourite food is ramen", "Ines's favourite colour is orange")


def ask(text: str = "What should we eat tonight?", stated=RAMEN) -> PlanRequest:
    memories = "\n".join(f"- (fact) {s}" for s in stated)
    return PlanRequest(Observation("Nova", 1, "ines", text), (), memories, ("Orion",), stated)


class Dispatched(list):
    def __call__(self, action):
        self.append(action)
        return None


def make(chat, library, **cfg) -> Planner:
    cfg.setdefault("memory_person", "third")  # the checks' logic; the second person has its own tests
    cfg.setdefault("answer_lead", False)  # scripted replies; the lead has its own tests
    return Planner(chat, library, PlannerConfig(**cfg), n_ctx=2048, max_tokens=200)


def two_sessions(library, tmp_path, answers, user, told, asked):
    """Session 1 hears ``told``; session 2, a new session on the same stores, is asked ``asked``.
    Returns session 2's turn and every prompt the planner was given."""
    replies = iter(answers)
    planned = []

    def respond(messages, schema):
        if "actions" not in str(schema):  # the memory controller's extraction and verdicts
            return '{"facts": [], "episode_importance": 3}'
        planned.append(messages)
        return next(replies)

    data = two_agents(memory={"long_term": True, "data_dir": str(tmp_path), "fsync": False},
                      coordinator={"addressed_share": 0.95})
    result = None
    for lines in (told, [asked]):
        s = build_session(
            config_from_dict(data, "test"), Components(ReplayChat(responder=respond), HashEmbedder(), library)
        )
        try:
            for line in lines:
                result = s.turn(line, user_id=user)
        finally:
            s.close()
    return result, planned


@pytest.mark.parametrize(("words", "about"), [
    ("What should we eat tonight?", True),
    ("Do you remember my favourite colour?", True),
    ("Suggest a hobby activity for me this afternoon.", True),
    ("Recommend me a film.", True),
    ("My favourite food is ramen.", False),  # a statement: nothing to answer from memory
    ("What is your favourite colour?", False),  # about the robot
    ("Tell Orion a joke.", False),
])
def test_the_check_applies_to_questions_and_requests_about_the_user(words, about):
    assert asks_about_user(words) is about


def test_memory_words_are_what_the_user_did_not_just_say():
    keys = memory_words(RAMEN, "What should we eat tonight?", ["ines", "Nova"])
    assert keys == {"ramen", "orang"}
    # (how a preference is held, its kind, the user's name and the question's own words never count)
    assert memory_words(["Ines spends most weekends on hiking"], "Suggest a hobby.", ["ines"]) == {"hik"}
    assert uses_memory("How about a hike up the hill?", frozenset({"hik"}))
    assert uses_memory("K-pop, of course!", memory_words(["Chloe's favourite music is k-pop"], "Some music?"))
    assert not uses_memory(
        "What genre do you prefer?", memory_words(["Chloe's favourite music is k-pop"], "music?")
    )
    assert uses_memory("I love biryania!", frozenset({"biryani"}))  # the model's misspelling still used it
    assert not uses_memory("I like teamwork.", frozenset({"tea"}))  # a short key matches whole words only


def test_statements_are_the_facts_and_the_users_own_words_never_the_robots():
    hits = [
        MemoryHit("The user's favourite food is ramen", "semantic", 0.9, {"user_id": "ines"}),
        MemoryHit(
            'ines said: "I spend most weekends on hiking." Nova replied: "I love pasta!"',
            "episodic",
            0.8,
            {"user_id": "ines"},
        ),
        MemoryHit("The robots meet at noon", "semantic", 0.7, {"user_id": "__shared__"}),
    ]
    assert user_statements(hits) == ["Ines's favourite food is ramen",
                                     'Ines said: "Ines spends most weekends on hiking."']
    assert user_statements(hits[::-1])[0] == "Ines's favourite food is ramen"  # facts first


def test_a_question_back_is_replanned_with_the_memories_named_before_anything_is_said(library):
    chat = PrefillReplayChat([policy(say("Sure! What kind of food do you fancy?"), WAVE),
                              policy(say("Ramen, of course: your favourite!"), WAVE)])
    sent = Dispatched()
    p = make(chat, library, memory_person="second").plan("Nova", NOVA, ask(), dispatch=sent)
    assert p.attempts == 2 and p.speech == "Ramen, of course: your favourite!"
    assert [a.name for a in sent] == ["speak", "gesture"]  # the question back never went out
    first, second = chat.calls[0]["messages"], chat.calls[1]["messages"]
    assert second[:-1] == first[:-1] and second[-1].content.startswith(first[-1].content)
    # quoted as said to the user: "your" inside the quote is the user's, not the robot's
    assert second[-1].content.endswith(
        '(Answer Ines with what you remember, for example: "Your favourite food is ramen. '
        'Your favourite colour is orange.")')
    assert any("used nothing recalled" in e for e in p.errors)
    # greedy, the same words came back in 2 of the first 8 of these retries: the unused reply is banned
    assert (
        chat.calls[1]["avoid"] == ["Sure! What kind of food do you fancy?"]
        and chat.calls[1]["temperature"] == 0.0
    )


def test_in_the_third_person_the_reminder_names_the_user(library):
    chat = PrefillReplayChat([policy(say("Sure! What kind of food do you fancy?"), WAVE),
                              policy(say("Ramen, of course: your favourite!"), WAVE)])
    make(chat, library, memory_person="third").plan("Nova", NOVA, ask(), dispatch=Dispatched())
    assert chat.calls[1]["messages"][-1].content.endswith(
        "(Answer Ines with what you remember: Ines's favourite food is ramen; "
        "Ines's favourite colour is orange.)")


def test_an_answer_in_the_words_of_the_question_is_not_an_echo_when_it_says_what_was_remembered(library):
    """Seen in the 1.5B runs: the memory retry's right answer was dropped as a copy of the question."""
    asked = ask("What do I like to do in my free time?", stated=("Ruth spends most weekends on chess",))
    chat = PrefillReplayChat([policy(say("I like to play chess in my free time."))])
    p = make(chat, library).plan("Nova", NOVA, asked, dispatch=Dispatched())
    # (and it is said as the user's: as_said_to_user)
    assert p.speech == "You like to play chess in your free time." and p.attempts == 1
    # the same words with nothing remembered are still a copy of the question
    chat = PrefillReplayChat([policy(say("I like to play chess in my free time.")), policy(say("Chess!"))])
    p = make(chat, library).plan("Nova", NOVA, ask("What do I like to do in my free time?", stated=()),
                                 dispatch=Dispatched())
    assert p.attempts == 2 and any("echo" in e for e in p.errors)


def test_a_reply_that_uses_a_memory_is_not_checked_again(library):
    chat = PrefillReplayChat([policy(say("Ramen tonight! Nothing beats it."))])
    p = make(chat, library).plan("Nova", NOVA, ask(), dispatch=Dispatched())
    assert p.attempts == 1 and not p.errors


@pytest.mark.parametrize(
    "request_",
    [
        ask("My favourite food is ramen."),  # not a question about the user
        ask(stated=()),  # nothing recalled
        ask(
            "What should we eat, ramen?", stated=RAMEN[:1]
        ),  # the user named all there is: nothing left to check for
    ],
)
def test_no_check_without_a_question_about_the_user_and_something_to_use(library, request_):
    chat = PrefillReplayChat(
        [policy(say("Sure! What kind of food do you fancy?")), policy(say("never reached"))]
    )
    p = make(chat, library).plan("Nova", NOVA, request_, dispatch=Dispatched())
    assert p.attempts == 1


def test_the_check_can_be_switched_off_and_is_tried_once(library):
    reply = policy(say("Sure! What kind of food do you fancy?"))
    chat = PrefillReplayChat([reply, reply])
    p = make(chat, library, memory_check=False).plan("Nova", NOVA, ask(), dispatch=Dispatched())
    assert p.attempts == 1
    # a second reply that still uses nothing is said: a question back is better than silence
    chat = PrefillReplayChat(
        [reply, policy(say("Tell me: what do you fancy?")), policy(say("never reached"))]
    )
    sent = Dispatched()
    p = make(chat, library).plan("Nova", NOVA, ask(), dispatch=sent)
    assert p.attempts == 2 and p.speech == "Tell me: what do you fancy?" and len(sent) == 1


def test_the_whole_policy_path_checks_too(library):
    chat = ReplayChat([policy(say("I like pasta myself.")), policy(say("You love ramen, so ramen it is."))])
    p = make(chat, library, stream=False).plan("Nova", NOVA, ask())
    assert p.attempts == 2 and "ramen" in p.speech
    assert "what you remember: Ines's favourite food is ramen" in chat.calls[1]["messages"][-1].content
    assert [c["temperature"] for c in chat.calls] == [0.0, PlannerConfig().retry_temperature]


def test_a_session_checks_against_what_it_recalled(library, tmp_path):
    """Session 1 stores a preference; in session 2 the first reply ignores it and is planned again."""
    answers = [policy(say("Lovely to hear.")),  # session 1
               policy(say("Hmm, what are you in the mood for?")), policy(say("Ramen, I'd say!"))]
    r, planned = two_sessions(library, tmp_path, answers, "ines", ["Nova, my favourite food is ramen."],
                              "Nova, what should we eat tonight?")
    speech = [a.policy.speech for a in r.answers]
    assert speech == ["Ramen, I'd say!"], speech
    # the session's default: memories quoted as the robot would say them to Ines
    assert '(Answer Ines with what you remember, for example: "You told me: your favourite food is ramen.' \
        in planned[-1][-1].content
    assert "- (episode" in planned[-1][-1].content and "You told me: your favourite food is ramen" in \
        planned[-1][-1].content.split("(Answer Ines")[0]


def test_the_reminder_names_facts_and_only_the_reported_words_that_add_to_them(library):
    stated = ("Ruth's favourite colour is teal", "Ruth's favourite drink is green tea",
              'Ruth said: "Hi, this is Ruth. Ruth really loves the colour teal, it\'s Ruth\'s favourite."',
              'Ruth said: "Ruth spends most weekends on knitting."')
    chat = PrefillReplayChat([policy(say("Sure! What would you like?")), policy(say("Knitting, of course."))])
    make(chat, library).plan(
        "Nova", NOVA, ask("What do I like to do in my free time?", stated), dispatch=Dispatched()
    )
    assert chat.calls[1]["messages"][-1].content.endswith(
        "(Answer Ines with what you remember: Ruth's favourite "
        "colour is teal; Ruth's favourite drink is green tea; "
        'Ruth said: "Ruth spends most weekends on knitting."'
        ".)"
    )


def test_the_memory_retry_bans_the_whole_unused_speech_with_the_sentences_dropped_as_echoes(library):
    # seen: "Sure, I can suggest a dinner you might enjoy!" was dropped as a copy of the question, so
    # only the rest was banned, and the retry opened with the same copy again
    reply = "Sure, I can suggest a dinner you might enjoy! Let's try something new."
    chat = PrefillReplayChat([policy(say(reply)), policy(say("Tempura, your favourite!"))])
    make(chat, library).plan(
        "Nova",
        NOVA,
        ask("Can you suggest a dinner I would enjoy?", ("Ines's favourite food is tempura",)),
        dispatch=Dispatched(),
    )
    assert chat.calls[1]["avoid"] == [reply]


def test_the_first_person_gloss_said_as_the_answer_is_an_echo(library):
    # the 0.5B answered "Do you remember my favourite colour?" with the prompt's gloss
    chat = PrefillReplayChat([policy(say("Ines means Ines by I, me and my, not you.")),
                              policy(say("Orange, of course!"))])
    p = make(chat, library).plan(
        "Nova", NOVA, ask("Do you remember my favourite colour?"), dispatch=Dispatched()
    )
    assert p.speech == "Orange, of course!" and any("echo" in e for e in p.errors)


def test_a_memory_retry_after_a_sampled_refusal_retry_is_greedy(library):
    # the 0.5B study stopped here: a refusal's retry is sampled, and the memory retry's ban then went
    # to the backend with temperature 0.7, which llama.cpp's ban refuses
    chat = PrefillReplayChat(
        [
            policy(say("I'm sorry, but I can't assist with that.")),
            policy(say("Well, what would you like?")),
            policy(say("Well, ramen, of course!")),
        ]
    )
    p = make(chat, library).plan("Nova", NOVA, ask(), dispatch=Dispatched())
    assert p.speech == "Well, ramen, of course!"
    assert [(c["temperature"], bool(c.get("avoid"))) for c in chat.calls] == [
        (0.0, False),
        (0.7, False),
        (0.0, True),
    ]


# what the 1.5B answered "Any ideas for what I could do this weekend?" with (session 7's memory block)
OMAR = ("Omar's favourite sport to watch is hockey", "Omar spends most weekends on photography",
        "Omar's favourite dish is biryani")
WEEKEND = "Any ideas for what I could do this weekend?"


def focused(text: str = WEEKEND, stated=OMAR, relevance=(0.21, 0.33, 0.08)) -> PlanRequest:
    return PlanRequest(Observation("Nova", 1, "omar", text), (), "", ("Orion",), stated, relevance)


def test_with_relevance_only_the_nearest_memories_count_and_are_named(library):
    chat = PrefillReplayChat([policy(say("I remember you love watching hockey!")),
                              policy(say("Take your camera out: photography in the park!"))])
    p = make(chat, library).plan("Nova", NOVA, focused(), dispatch=Dispatched())
    assert p.attempts == 2 and "photography" in p.speech
    assert chat.calls[1]["messages"][-1].content.endswith(
        "(Answer Omar with what you remember: Omar spends most weekends on photography.)")
    assert make(chat, library).memory_keys("Nova", focused()) == {"photography"}
    # unmeasured, any memory counts, as before
    chat = PrefillReplayChat([policy(say("I remember you love watching hockey!"))])
    assert make(chat, library).plan("Nova", NOVA, focused(relevance=()), dispatch=Dispatched()).attempts == 1


@pytest.mark.parametrize(("relevance", "named"), [
    ((0.21, 0.33, 0.08), {"photography"}),  # 0.21 is more than 0.05 below the nearest
    ((0.30, 0.33, 0.08), {"photography", "hockey", "watch"}),  # within the margin: both
    ((0.10, 0.12, 0.08), {"photography", "hockey", "watch", "biryani"}),  # below the floor: all
])
def test_the_focus_margin_and_floor(library, relevance, named):
    assert make(ReplayChat([]), library).memory_keys("Nova", focused(relevance=relevance)) == named


def test_the_second_try_names_the_nearest_memory_first(library):
    chat = PrefillReplayChat([policy(say("What would you like?")), policy(say("Photography!"))])
    make(chat, library).plan("Nova", NOVA, focused(relevance=(0.30, 0.33, 0.08)), dispatch=Dispatched())
    assert chat.calls[1]["messages"][-1].content.endswith("(Answer Omar with what you remember: "
                                                          "Omar spends most weekends on photography; "
                                                          "Omar's favourite sport to watch is hockey.)")


def test_a_nearest_memory_the_user_already_named_leaves_the_others_to_check(library):
    # the user's words contain all of the nearest statement: any other memory then counts
    asked = focused("Should I do photography this weekend?")
    assert make(ReplayChat([]), library).memory_keys("Nova", asked) == {"hockey", "watch", "biryani"}


def test_statements_leave_out_the_users_questions_and_requests():
    # session 2's own earlier request was the statement nearest to the next request for a suggestion
    hits = [
        MemoryHit(
            'ines said: "Suggest a hobby activity for me this afternoon."',
            "episodic",
            0.9,
            {"user_id": "ines"},
        ),
        MemoryHit(
            'ines said: "My favourite food is ramen. What is yours?" Nova replied: "Pasta."',
            "episodic",
            0.8,
            {"user_id": "ines"},
        ),
        MemoryHit('ines said: "Do you remember my favourite colour?"', "episodic", 0.7, {"user_id": "ines"}),
    ]
    assert user_statements(hits) == ['Ines said: "Ines\'s favourite food is ramen."']


def test_a_session_names_the_memory_nearest_the_question(library, tmp_path):
    """The agent measures how near each recalled statement
    is to the question; the reply must use the nearest."""
    answers = [policy(say("Nice.")), policy(say("Nice.")),  # session 1
               policy(say("Hockey on TV, of course!")), policy(say("Take photos in the old town!"))]
    r, planned = two_sessions(
        library,
        tmp_path,
        answers,
        "omar",
        ["Nova, I spend most weekends on photography.", "Nova, my favourite sport to watch is hockey."],
        "Nova, what could I do on most weekends?",
    )
    assert [a.policy.speech for a in r.answers] == ["Take photos in the old town!"]
    reminder = planned[-1][-1].content.rsplit("(Answer Omar", 1)[1]
    assert "photography" in reminder and "hockey" not in reminder


BIRYANI = ("Zara said: \"Nothing beats biryani, honestly my favourite dish.\"",)


@pytest.mark.parametrize(
    ("said", "spoken"),
    [
        (
            "I love biryania!",
            "I love biryani!",
        ),  # the 1.5B's recall, which the study's measure does not count
        ("Biryania tonight, Zara.", "Biryani tonight, Zara."),
        ("biryaniq and biryani", "biryani and biryani"),
        ("Two biryanis, please.", "Two biryanis, please."),  # an English ending: another word, kept
        ("Biryani's smell is the best.", "Biryani's smell is the best."),
        (
            "Biryanipuri is a place.",
            "Biryanipuri is a place.",
        ),  # more than two letters longer: a word of its own
        (
            "Nothing beats a honest answer.",
            "Nothing beats a honest answer.",
        ),  # the statement's words only when longer
    ],
)
def test_a_misspelt_memory_word_is_said_as_the_memory_spells_it(said, spoken):
    assert respell(said, BIRYANI) == spoken


def test_words_that_extend_a_memory_word_with_an_english_ending_are_kept():
    stated = ("Ines's favourite colour is green", "Ines spends most weekends on painting")
    assert respell("Greener hills and a painter's eye.", stated) == "Greener hills and a painter's eye."
    assert respell("Paintingo?", stated) == "Painting?"
    assert (
        respell("teals", ("Maya's favourite colour is teal",)) == "teals"
    )  # four letters: too short to judge


@pytest.mark.parametrize("stream", [True, False])
def test_both_paths_say_the_memory_word_as_stored_and_count_it_as_used(library, stream):
    asked = ask("What should we eat tonight?", stated=BIRYANI)
    chat = (PrefillReplayChat if stream else ReplayChat)(
        [policy(say("I love biryania!")), policy(say("never reached"))]
    )
    sent = Dispatched()
    p = make(chat, library, stream=stream).plan("Nova", NOVA, asked, dispatch=sent if stream else None)
    assert p.speech == "I love biryani!" and p.attempts == 1
    if stream:
        assert [a.params["text"] for a in sent] == ["I love biryani!"]


TURQUOISE = frozenset({"turquois", "chess", "paella", "jazz"})


@pytest.mark.parametrize(
    ("said", "told"),
    [
        # the 1.5B's answers in the memory block, the user's preference in the robot's own first person
        (
            "Yes, I remember my favourite colour is turquoise.",
            "Yes, I remember your favourite colour is turquoise.",
        ),
        ("I like playing chess in my spare time.", "You like playing chess in your spare time."),
        ("Yes, my favourite is paella.", "Yes, your favourite is paella."),
        (
            "Sure! My favourite music is jazz, so I really love Coltrane.",
            "Sure! Your favourite music is jazz, so you really love Coltrane.",
        ),
        # kept: the robot's own taste, shared or not about a memory, or no preference held as "my ..."
        ("I love jazz too! My favourite is Coltrane.", "I love jazz too! My favourite is Coltrane."),
        ("My favourite colour is turquoise as well.", "My favourite colour is turquoise as well."),
        ("I love paella.", "I love paella."),
        ("In my opinion, chess is great.", "In my opinion, chess is great."),
        ("My favourite robot is Orion. Chess it is!", "My favourite robot is Orion. Chess it is!"),
    ],
)
def test_a_remembered_preference_is_told_as_the_users(said, told):
    from m2hri_edge.planning.speech import as_said_to_user

    assert as_said_to_user(said, TURQUOISE) == told
    assert as_said_to_user(said, frozenset()) == said  # only on the turns the memory check applies to


@pytest.mark.parametrize(
    ("asked", "said", "told"),
    [
        (
            "What colour do I like best?",
            "I like navy blue best! It's a classic.",
            "You like navy blue best! It's a classic.",
        ),
        ("Which animals do I love most?", "I love owls most!", "You love owls most!"),
        ("Which animals do I love most?", "I love owls too!", "I love owls too!"),
        (
            "What should we eat tonight?",
            "I love paella.",
            "I love paella.",
        ),  # the question holds no preference of its own
    ],
)
def test_an_answer_that_mirrors_the_users_question_is_told_as_the_users(asked, said, told):
    from m2hri_edge.planning.speech import as_said_to_user

    assert as_said_to_user(said, frozenset({"navy", "blue", "owl", "paella"}), asked) == told


@pytest.mark.parametrize("stream", [True, False])
def test_both_paths_tell_the_user_their_own_preference(library, stream):
    asked = ask("Do you remember my favourite colour?", stated=("Chloe's favourite colour is turquoise",))
    chat = (PrefillReplayChat if stream else ReplayChat)(
        [policy(say("Yes, I remember my favourite colour is turquoise."))]
    )
    p = make(chat, library, stream=stream).plan(
        "Nova", NOVA, asked, dispatch=Dispatched() if stream else None
    )
    assert p.speech == "Yes, I remember your favourite colour is turquoise."


def test_a_reply_the_robot_gave_in_a_recalled_episode_is_not_said_again(library):
    """Omar's weekend in the 1.5B's session-9 run: the
    memory retry said the robot's own reply of session 1."""
    hit = MemoryHit(
        'omar said: "I spend most weekends on photography." Nova replied: "That\'s a great hobby! '
        "What's your favorite camera model?\"",
        "episodic",
        1.0,
        {"user_id": "omar"},
    )
    from m2hri_edge.memory.records import recalled_replies

    said_before = tuple(recalled_replies([hit]))
    assert said_before == ("Nova: That's a great hobby! What's your favorite camera model?",)
    asked = PlanRequest(Observation("Nova", 1, "omar", "Any ideas for what I could do this weekend?"), (),
                        "", ("Orion",), ("Omar spends most weekends on photography",), (), said_before)
    chat = PrefillReplayChat([policy(say("How about a picnic in the park?")),
                              policy(say("That's a great hobby! What's your favorite camera model?")),
                              policy(say("Take your camera out: photography at the harbour!"))])
    sent = Dispatched()
    p = make(chat, library).plan("Nova", NOVA, asked, dispatch=sent)
    assert p.speech == "Take your camera out: photography at the harbour!" and p.attempts == 3
    assert any("echo" in e for e in p.errors)
    # the regeneration after the copy may not write the old reply's word runs either
    assert "That's a great hobby! What's your favorite camera model?" in chat.calls[2]["avoid"]


def test_a_recalled_reply_said_again_is_kept_where_it_uses_the_memory(library):
    """Chloe's weekend in session 9's second run: the memory retry copied the recalled reply, whose hiking
    sentence was then dropped as a repetition, and "That's great! What do y…" was said."""
    from m2hri_edge.memory.controller import episode_text
    from m2hri_edge.memory.records import MemoryTurn, recalled_replies

    old = (
        "That's great! Hiking sounds like a fun way to relax and enjoy the outdoors. What do you like about "
        "hiking the most: the views, the quiet trails, the fresh air or the exercise?"
    )
    text = episode_text(MemoryTurn("chloe", "s1", 3, "I spend most weekends on hiking.", (("Nova", old),)))
    assert text.endswith('the quiet trails, the fresh air…"')  # cut at a word's end
    said_before = tuple(recalled_replies([MemoryHit(text, "episodic", 1.0, {"user_id": "chloe"})]))
    asked = PlanRequest(
        Observation("Nova", 1, "chloe", "Any ideas for what I could do this weekend?"),
        (),
        "",
        ("Orion",),
        ("Chloe spends most weekends on hiking",),
        (),
        said_before,
    )
    copy = said_before[0].split(": ", 1)[1]
    chat = PrefillReplayChat([policy(say("Sure, what do you have in mind?")), policy(say(copy))])
    p = make(chat, library).plan("Nova", NOVA, asked, dispatch=Dispatched())
    assert p.speech == "That's great! Hiking sounds like a fun way to relax and enjoy the outdoors."


@pytest.mark.parametrize(("words", "lead"), [
    ("Which language am I learning?", "You"),
    ("Do you remember my pet's name?", "You"),
    ("My pet's name, do you remember it?", "You"),
    ("What should I order tonight?", "You"),
    ("Which team should we cheer for at the weekend?", ""),
    ("Let's pick a film for me.", ""),
    ("What is your favourite colour?", ""),
])
def test_an_answer_about_the_user_opens_with_you(words, lead):
    from m2hri_edge.planning.speech import answer_lead

    assert answer_lead(words) == lead


def test_an_answer_from_memory_about_the_user_is_begun_with_you(library):
    opening = '{"actions": [{"do": "speak", "text": "'
    chat = PrefillReplayChat([policy(say("Your favourite food is ramen, so ramen it is!"))])
    p = make(chat, library, answer_lead=True).plan("Nova", NOVA, ask("What should I eat tonight?"),
                                                   dispatch=Dispatched())
    assert chat.prefilled == [opening + "You"] and p.speech.startswith("Your favourite food is ramen")
    # about "we", or with nothing recalled that the reply must use, the model begins as it likes
    chat = PrefillReplayChat([policy(say("Ramen, of course!"))] * 2)
    make(chat, library, answer_lead=True).plan("Nova", NOVA, ask("What should we eat tonight?"),
                                               dispatch=Dispatched())
    make(chat, library, answer_lead=True).plan("Nova", NOVA, ask("What should I eat tonight?", ()),
                                               dispatch=Dispatched())
    assert chat.prefilled == [opening, opening]


@pytest.mark.parametrize(("focus", "words", "lead"), [
    (["Ines's favourite food is ramen"], "What should I eat tonight?", "Your favourite food is ramen."),
    # the stored fact before the user's words it came from; the words when they are all there is
    (['Ines said: "Ines grew up in Lisbon."', "Ines grew up in Lisbon."], "Where did I grow up?",
     "You grew up in Lisbon."),
    (['Ines said: "Ines grew up in Lisbon."'], "Where did I grow up?", "You told me you grew up in Lisbon."),
    # the user's greeting is left out of the words the answer begins with
    (['Ines said: "Hi, this is Ines. Osaka is where Ines was born and raised."'], "Where am I from?",
     "You told me Osaka is where you were born and raised."),
    (['Ines said: "Hi, this is Ines. Our rabbit is called Ziggy."', "Ines's rabbit is called Ziggy."],
     "What's my pet called?", "Your rabbit is called Ziggy."),
    (["Nairobi is where Ines was born and raised."], "Do you remember where I'm from?",
     "Nairobi is where you were born and raised."),
    (["Ines's brother Kwame lives nearby."], "What's my sibling called?", "Your brother Kwame lives nearby."),
    # two recalled statements that say different things: the model chooses
    (["Ines's favourite food is ramen", "Ines's favourite colour is orange"], "What do I like?", ""),
    (["Our rabbit's name is Biscuit."], "What's my pet called?", ""),  # "our" would be the robot's
    (["Ines told Nova about Orion's sister."], "What's my sibling called?", ""),  # names a robot
    (["Ines's favourite food is ramen"], "What should we eat tonight?", ""),  # about "we": no lead
    ([], "What should I eat tonight?", ""),
    (["Ines has been learning to play the cello with a teacher from the conservatory every Tuesday "
      "evening for years."], "Which instrument do I play?", ""),  # too long to say as it is
])
def test_an_answer_from_memory_begins_with_the_one_recalled_fact(focus, words, lead):
    from m2hri_edge.planning.speech import fact_lead

    assert fact_lead(focus, "Ines", words, ["ines", "Nova", "Orion"]) == lead


def test_the_planner_begins_the_answer_with_the_fact_nearest_the_question(library):
    opening = '{"actions": [{"do": "speak", "text": "'
    reply = policy(say("Your favourite food is ramen. Shall we find a ramen bar?"))
    chat = PrefillReplayChat([reply])
    request = ask("What should I eat tonight?")
    near = PlanRequest(request.observation, (), request.memories, ("Orion",), request.stated, (0.62, 0.31))
    p = make(chat, library, answer_lead=True).plan("Nova", NOVA, near, dispatch=Dispatched())
    assert chat.prefilled == [opening + "Your favourite food is ramen. "]
    assert p.speech.startswith("Your favourite food is ramen.")
    # both statements equally near: the recall is ambiguous, so only "You"
    chat = PrefillReplayChat([policy(say("You love ramen and orange things!"))])
    even = PlanRequest(request.observation, (), request.memories, ("Orion",), request.stated, (0.5, 0.49))
    make(chat, library, answer_lead=True).plan("Nova", NOVA, even, dispatch=Dispatched())
    assert chat.prefilled == [opening + "You"]
    # the other robot said the fact a moment ago: not the same words twice
    chat = PrefillReplayChat([policy(say("You do love ramen."))])
    said = PlanRequest(request.observation, ("Orion: Your favourite food is ramen. Ramen it is!",),
                       request.memories, ("Orion",), request.stated, (0.62, 0.31))
    make(chat, library, answer_lead=True).plan("Nova", NOVA, said, dispatch=Dispatched())
    assert chat.prefilled == [opening + "You"]
    # planner.fact_lead off: "You" as before
    chat = PrefillReplayChat([policy(say("You love ramen!"))])
    make(chat, library, answer_lead=True, fact_lead=False).plan("Nova", NOVA, near, dispatch=Dispatched())
    assert chat.prefilled == [opening + "You"]
