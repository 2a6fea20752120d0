"""Memory on the real components: all-MiniLM-L6-v2 embeddings and the llama.cpp chat models."""

from __future__ import annotations

import dataclasses
from typing import Any

import pytest

from m2hri_edge.config import LLMConfig, MemoryConfig
from m2hri_edge.memory import AgentMemory, MemoryRecord, MemoryTurn
from m2hri_edge.types import Observation

pytestmark = pytest.mark.model

DISTRACTORS = [
    "I went to the dentist on Monday and it was fine.",
    "My brother is moving to Berlin next month.",
    "The weather has been rainy all week.",
    "I am reading a book about the history of Rome.",
    "My car needs new tyres before winter.",
    "We watched a documentary about whales yesterday.",
    "I started a new job at the library.",
    "My neighbour's cat keeps visiting our garden.",
    "I have a meeting with my manager tomorrow morning.",
    "Last summer we travelled to Portugal by train.",
]


def _chat(name: str) -> Any:
    from m2hri_edge.backends.factory import make_chat_backend

    try:
        return make_chat_backend(LLMConfig(model=name, n_ctx=2048))
    except Exception as exc:  # noqa: BLE001 - missing model or llama.cpp: skip with the fix
        pytest.skip(f"chat model {name} not usable ({exc}); run `m2hri models install {name}`")


def test_preference_is_found_by_meaning_among_distractors(tmp_path: Any, real_embedder: Any) -> None:
    cfg = MemoryConfig(long_term=True, data_dir=str(tmp_path), fsync=False)
    texts = [*DISTRACTORS, "Sushi is my favourite food, I could eat it every day."]
    recs = [
        MemoryRecord(id=f"e{i}", kind="episodic", user_id="maya", text=f'maya said: "{t}"')
        for i, t in enumerate(texts)
    ]
    recs.append(
        MemoryRecord(
            id="other", kind="episodic", user_id="leo", text='leo said: "I love ramen more than anything."'
        )
    )
    with AgentMemory("Nova", cfg, embedder=real_embedder, chat=None, session_id="s") as mem:
        mem.ingest(recs)
        hits = mem.recall(
            Observation(agent="Nova", turn=1, user_id="maya", text="What should we have for dinner tonight?"),
            k=3,
        )
        dense = mem.search("What would I like to eat?", "maya", k=1, mode="dense")
    assert "e10" in [h.id for h in hits], [h.text for h in hits]
    assert dense[0].id == "e10"
    assert all(h.provenance["user_id"] == "maya" for h in hits)


def test_controller_pipeline_with_the_smallest_model(tmp_path: Any, real_embedder: Any) -> None:
    chat = _chat("smollm2-135m-instruct-q4_1")
    cfg = MemoryConfig(long_term=True, data_dir=str(tmp_path), fsync=False, controller_max_tokens=120)
    with AgentMemory("Nova", cfg, embedder=real_embedder, chat=chat, session_id="s1") as mem:
        mem.remember(
            MemoryTurn("maya", "s1", 1, "My favourite colour is teal.", (("Nova", "Teal is lovely!"),))
        )
        mem.remember(MemoryTurn("maya", "s1", 2, "I have two cats called Pixel and Byte.", ()))
        assert mem.flush(300)
        recs = mem.records("maya")
    # the 135M model's facts may be poor; the pipeline must still be sound: constrained JSON, episodes kept
    assert not mem.errors, mem.errors
    assert [r.turn for r in recs if r.kind == "episodic"] == [1, 2]
    for r in recs:
        assert r.user_id == "maya" and r.text.strip() and 0.0 <= r.importance <= 1.0
    assert {op.verdict for op in mem.decisions} <= {"ADD", "UPDATE", "DELETE", "NOOP"}
    assert sum(op.kind == "episodic" and op.verdict == "ADD" for op in mem.decisions) == 2


@pytest.mark.slow
def test_controller_extracts_and_updates_a_preference_with_qwen_0_5b(
    tmp_path: Any, real_embedder: Any
) -> None:
    chat = _chat("qwen2.5-coder-0.5b-instruct-q4_k_m")
    cfg = dataclasses.replace(MemoryConfig(long_term=True, data_dir=str(tmp_path), fsync=False))
    with AgentMemory("Nova", cfg, embedder=real_embedder, chat=chat, session_id="s1") as mem:
        mem.remember(MemoryTurn("maya", "s1", 1, "Hi, I'm Maya. My favourite colour is teal.", ()))
        assert mem.flush(300)
        facts = [r.text for r in mem.records("maya") if r.kind == "semantic"]
    assert any("teal" in f.lower() for f in facts), facts
    with AgentMemory("Nova", cfg, embedder=real_embedder, chat=None, session_id="s2") as mem:
        hits = mem.recall(
            Observation(agent="Nova", turn=1, user_id="maya", text="Which colour do I like?"), k=2
        )
    assert any("teal" in h.text.lower() for h in hits)


# questions of session 7's 1.5B memory block whose replies used the wrong memory, the statement wanted and
# the one used, as the stores held them; by cosine alone (kind_weight = 0) MiniLM tells a colour from a
# drink clearly, an activity from a sport to watch only narrowly, so there both were kept
CASES = [
    (
        "If you painted something for me, which colour should you use?",
        "Ines's favourite colour is orange",
        "Ines's favourite drink is mint tea",
        False,
    ),
    (
        "What should we eat tonight?",
        "Ines's favourite food is ramen",
        "Ines's favourite colour is orange",
        False,
    ),
    (
        "Any ideas for what I could do this weekend?",
        "Omar spends most weekends on photography",
        "Omar's favourite sport to watch is hockey",
        True,
    ),
    (
        "Suggest a hobby activity for me this afternoon.",
        "Maya loves hiking",
        "Maya's favourite sport to watch is volleyball",
        True,
    ),
]


@pytest.mark.parametrize(("question", "wanted", "wrong", "both_kept", "kind_weight"),
                         # with the kind affinity the weekend and the hobby stay apart; hiking is near a sport
                         [(*c, 0.0) for c in CASES] + [(*c[:3], "hiking" in c[1], 0.3) for c in CASES])
def test_relevance_keeps_the_memory_the_question_wants(tmp_path: Any, real_embedder: Any, question: str,
                                                       wanted: str, wrong: str, both_kept: bool,
                                                       kind_weight: float) -> None:
    from m2hri_edge.config import PlannerConfig

    cfg = MemoryConfig(long_term=True, data_dir=str(tmp_path), fsync=False, kind_weight=kind_weight)
    with AgentMemory("Nova", cfg, embedder=real_embedder, chat=None, session_id="s") as mem:
        near, far = mem.relevance(question, [wanted, wrong])
    planner = PlannerConfig()
    best = max(near, far)
    assert best >= planner.memory_focus_floor and near >= best - planner.memory_focus_margin, (near, far)
    assert (far >= best - planner.memory_focus_margin) is both_kept, (near, far)


# Diego's memories in the 1.5B's memory run (s0-v008) when he asked about his weekend (the second
# question of session 2), with the importance the controller gave each, the robots' replies shortened:
# the chess episode (importance 0, and no fact was extracted from it) was never recalled
IMPORTANCE = {"f5": 0.75, "e3": 0.0, "e4": 0.0, "e5": 0.25}
DIEGO = [
    ("f1", "semantic", "Diego's favourite food is dumplings"),
    ("f2", "semantic", "The user's favourite colour is navy blue"),
    ("f3", "semantic", "The user really likes navy blue"),
    ("f4", "semantic", "Diego's favourite music is punk rock"),
    ("f5", "semantic", "The user is named Diego"),
    (
        "e1",
        "episodic",
        "diego said: \"Hi, I'm Diego. I really love the colour navy blue, it's my favourite.\" "
        'Nova replied: "That\'s so cool! I love navy blue too. What do you think about it?"',
    ),
    (
        "e2",
        "episodic",
        'diego said: "I could eat dumplings every day, it\'s my favourite food." '
        'Nova replied: "That\'s a great idea! I love dumplings too."',
    ),
    (
        "e3",
        "episodic",
        'diego said: "In my free time I love chess." Nova replied: "That\'s amazing! I\'ve never '
        "played chess before. What's your favorite chess piece?\"",
    ),
    (
        "e4",
        "episodic",
        'diego said: "My favourite music is punk rock." Nova replied: "That\'s a really cool choice! '
        'I love punk rock too."',
    ),
    (
        "e5",
        "episodic",
        'diego said: "If you painted something for me, which colour should you use?" '
        'Nova replied: "I think I\'d use navy blue for something."',
    ),
]
WEEKEND = "Any ideas for what I could do this weekend?"


def test_the_kind_affinity_finds_the_hobby_a_weekend_question_asks_for(real_embedder: Any) -> None:
    from m2hri_edge.memory.kinds import affinity_of

    texts = [
        "In my free time I love chess.",
        "My favourite food is dumplings.",
        "My favourite animals are otters.",
        "The user is named Diego",
        "I went to the dentist on Monday and it was fine.",
    ]
    a = affinity_of(real_embedder, WEEKEND, texts)
    assert a[0] > 0.4 and max(a[1:]) < 0.25, a  # cosine alone: 0.05 for the hobby, as for the food
    b = affinity_of(real_embedder, "Which animal should we go and see at the zoo?", texts)
    assert b[2] == b.max() and b[2] > 0.4, b


@pytest.mark.parametrize("kind_weight", [0.0, 0.3])
def test_a_question_about_the_user_ranks_the_memory_of_its_kind_first(tmp_path: Any, real_embedder: Any,
                                                                      kind_weight: float) -> None:
    from m2hri_edge.config import PlannerConfig

    cfg = MemoryConfig(long_term=True, data_dir=str(tmp_path), fsync=False, kind_weight=kind_weight)
    asked = Observation(agent="Nova", turn=3, user_id="diego", text=WEEKEND)
    with AgentMemory("Nova", cfg, embedder=real_embedder, chat=None, session_id="s") as mem:
        mem.ingest([MemoryRecord(id=i, kind=k, user_id="diego", text=t, importance=IMPORTANCE.get(i, 0.5))
                    for i, k, t in DIEGO])
        hits = [h.id for h in mem.recall(asked, about_user=True)]
        plain = [h.id for h in mem.recall(asked)]
        food, chess = mem.relevance(WEEKEND, ["Diego's favourite food is dumplings",
                                              'Diego said: "In my free time I love chess."'])
    assert len(hits) == cfg.top_k
    if kind_weight:
        assert hits.index("e3") <= 2, hits  # by meaning and importance alone it is the last of five
        assert chess - food > 2 * PlannerConfig().memory_focus_margin  # the check's focus: the hobby alone
    else:
        assert hits == plain and hits.index("e3") == 4
        assert max(chess, food) < 0.15  # by cosine alone neither reaches the focus floor: any memory counts
    assert plain.index("e3") == 4  # only a question about the user is ranked by kind

