"""AgentMemory end to end with fast fakes: scoping, isolation between agents, the controller's verdicts,
forgetting, the without-memory condition, background writes and concurrent reads."""

from __future__ import annotations

import dataclasses
import json
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from memory_fakes import scripted_chat

from m2hri_edge.backends.fakes import HashEmbedder, ReplayChat
from m2hri_edge.config import MemoryConfig
from m2hri_edge.memory import (
    AgentMemory,
    EmbeddingMismatchError,
    MemoryLockedError,
    MemoryRecord,
    MemoryTurn,
    NullMemory,
    forget_user,
    open_memory,
    render_hits,
)
from m2hri_edge.memory.records import MemoryHit
from m2hri_edge.perspective import third_person
from m2hri_edge.types import Observation


def _obs(user: str, text: str, agent: str = "nao_a") -> Observation:
    return Observation(agent=agent, turn=1, user_id=user, text=text)


def _prefs(user_line: str) -> list[tuple[str, int]]:
    """Scripted extraction: 'my favourite X is Y' -> a fact."""
    text = user_line.split(":", 1)[1].strip().strip('"').rstrip(".")
    if "favourite" in text:
        return [(text.replace("My", "The user's").replace("my", "the user's"), 4)]
    return []


def _turn(user: str, text: str, n: int = 1, session: str = "s1") -> MemoryTurn:
    return MemoryTurn(user, session, n, text, replies=(("nao_a", "Good to know!"),))


def test_recall_is_scoped_to_the_user(mem_cfg: MemoryConfig, embedder: HashEmbedder) -> None:
    with open_memory("nao_a", mem_cfg, embedder=embedder, chat=scripted_chat(_prefs), session_id="s1") as mem:
        mem.remember(_turn("alice", "My favourite colour is purple"))
        mem.remember(_turn("bob", "My favourite colour is orange"))
        assert mem.flush(10), mem.errors
        alice = mem.recall(_obs("alice", "what is my favourite colour?"))
        bob = mem.recall(_obs("bob", "what is my favourite colour?"))
        carol = mem.recall(_obs("carol", "what is my favourite colour?"))
    assert alice and all(h.provenance["user_id"] == "alice" for h in alice)
    assert any("purple" in h.text for h in alice) and not any("orange" in h.text for h in alice)
    assert bob and not any("purple" in h.text for h in bob)
    assert carol == []
    assert alice[0].kind == "semantic" and "purple" in alice[0].text


def test_shared_scope_is_seen_by_every_user_only_when_configured(
    mem_cfg: MemoryConfig, embedder: HashEmbedder
) -> None:
    shared = MemoryRecord(
        id="g1", kind="semantic", user_id="__shared__", text="The lab's coffee machine is broken"
    )
    for on in (False, True):
        cfg = dataclasses.replace(mem_cfg, shared_scope=on)
        with AgentMemory("nao_a", cfg, embedder=embedder, chat=None, session_id="s") as mem:
            mem.ingest([shared])
            hits = mem.recall(_obs("alice", "is the coffee machine working?"))
        assert any(h.id == "g1" for h in hits) is on


def test_one_agent_never_reads_another_agents_files(mem_cfg: MemoryConfig, embedder: HashEmbedder) -> None:
    with open_memory("nao_a", mem_cfg, embedder=embedder, chat=scripted_chat(_prefs), session_id="s1") as a:
        a.remember(_turn("alice", "My favourite food is ramen"))
        a.flush(10)
    a_dir = (Path(mem_cfg.data_dir) / "nao_a").resolve()
    opened: list[str] = []

    def hook(event: str, args: tuple) -> None:
        if event == "open" and isinstance(args[0], (str, Path)):
            opened.append(str(Path(args[0]).resolve()))

    sys.addaudithook(hook)  # audit hooks cannot be removed; this one only records into a list
    watching = True
    try:
        with open_memory(
            "nao_b", mem_cfg, embedder=embedder, chat=scripted_chat(_prefs), session_id="s1"
        ) as b:
            b.remember(_turn("alice", "My favourite drink is tea"))
            b.flush(10)
            hits = b.recall(_obs("alice", "what food do I like? ramen?", agent="nao_b"))
    finally:
        watching = False
    assert watching is False
    assert not any(p.startswith(str(a_dir)) for p in opened), "nao_b opened a file of nao_a"
    assert hits and not any("ramen" in h.text.split("said")[0] for h in hits if h.kind == "semantic")
    assert all("ramen" not in h.text for h in hits)


def test_update_supersedes_and_keeps_history(mem_cfg: MemoryConfig, embedder: HashEmbedder) -> None:
    chat = scripted_chat(_prefs, verdict=lambda prompt: ("UPDATE", "1"))
    cfg = dataclasses.replace(mem_cfg, related_similarity=0.3)
    with AgentMemory("nao_a", cfg, embedder=embedder, chat=chat, session_id="s1") as mem:
        mem.remember(_turn("alice", "My favourite colour is purple", 1))
        mem.remember(_turn("alice", "My favourite colour is green", 2))
        mem.flush(10)
        hits = mem.search("favourite colour", "alice", kinds=("semantic",))
        history = mem.records("alice", include_history=True)
    assert [h.text for h in hits] == ["The user's favourite colour is green"]
    old = [r for r in history if r.kind == "semantic" and "purple" in r.text]
    new = [r for r in history if r.kind == "semantic" and "green" in r.text]
    assert (
        old[0].status == "superseded" and old[0].superseded_by == new[0].id and new[0].supersedes == old[0].id
    )
    decide_calls = [c for c in chat.calls if "verdict" in c["schema"]["properties"]]
    assert len(decide_calls) == 1 and "purple" in decide_calls[0]["messages"][-1].content


def test_delete_verdict_removes_the_old_memory(mem_cfg: MemoryConfig, embedder: HashEmbedder) -> None:
    def facts(line: str) -> list[tuple[str, int]]:
        if "anymore" in line:
            return [("The user no longer likes the colour purple", 3)]
        return [("The user likes the colour purple", 3)]

    cfg = dataclasses.replace(mem_cfg, related_similarity=0.3)
    chat = scripted_chat(facts, verdict=lambda prompt: ("DELETE", "1"))
    with AgentMemory("nao_a", cfg, embedder=embedder, chat=chat, session_id="s1") as mem:
        mem.remember(_turn("alice", "I like purple", 1))
        mem.remember(_turn("alice", "I don't like purple anymore", 2))
        mem.flush(10)
        semantic = mem.records("alice", include_history=True)
    assert not [r for r in semantic if r.kind == "semantic"]


def test_duplicates_are_filtered_without_asking_the_model(
    mem_cfg: MemoryConfig, embedder: HashEmbedder
) -> None:
    chat = scripted_chat(_prefs)
    with AgentMemory("nao_a", mem_cfg, embedder=embedder, chat=chat, session_id="s1") as mem:
        for n in range(3):
            mem.remember(_turn("alice", "My favourite colour is purple", n))
        mem.flush(10)
        facts = [r for r in mem.records("alice") if r.kind == "semantic"]
        episodes = [r for r in mem.records("alice") if r.kind == "episodic"]
        verdicts = [op.verdict for op in mem.decisions]
    assert len(facts) == 1 and len(episodes) == 1
    assert verdicts.count("NOOP") == 4
    assert not [c for c in chat.calls if "verdict" in c["schema"]["properties"]]


def test_unusable_model_answer_keeps_the_episode(mem_cfg: MemoryConfig, embedder: HashEmbedder) -> None:
    from m2hri_edge.backends.fakes import ReplayChat

    with AgentMemory(
        "nao_a", mem_cfg, embedder=embedder, chat=ReplayChat(default="not json"), session_id="s"
    ) as mem:
        mem.remember(_turn("alice", "My favourite colour is purple"))
        mem.flush(10)
        recs = mem.records("alice")
    assert [r.kind for r in recs] == ["episodic"] and "purple" in recs[0].text


def test_memories_survive_a_new_process_and_carry_provenance(
    mem_cfg: MemoryConfig, embedder: HashEmbedder
) -> None:
    with AgentMemory("nao_a", mem_cfg, embedder=embedder, chat=scripted_chat(_prefs), session_id="s1") as mem:
        mem.remember(MemoryTurn("alice", "s1", 7, "My favourite sport is tennis", timestamp=1_700_000_000.0))
        mem.flush(10)
    with AgentMemory("nao_a", mem_cfg, embedder=embedder, chat=None, session_id="s2") as mem:
        hits = mem.recall(_obs("alice", "which sport do I like?"))
        assert mem.flush(10)
        fact = next(r for r in mem.records("alice") if r.kind == "semantic")
    top = hits[0]
    assert "tennis" in top.text
    assert top.provenance["session_id"] == "s1" and top.provenance["turn"] == 7
    assert top.provenance["created_at"] == 1_700_000_000.0
    assert fact.source_text.startswith("User (alice): My favourite sport is tennis")
    assert fact.last_accessed > fact.created_at, "recall did not update last_accessed"
    line = render_hits(hits).splitlines()[0]
    assert line.startswith("- (fact) ") and "tennis" in line


def test_forget_user_removes_everything_from_every_agent(
    mem_cfg: MemoryConfig, embedder: HashEmbedder
) -> None:
    for agent in ("nao_a", "nao_b"):
        with AgentMemory(
            agent, mem_cfg, embedder=embedder, chat=scripted_chat(_prefs), session_id="s1"
        ) as mem:
            mem.remember(_turn("alice", "My favourite colour is vermilion"))
            mem.remember(_turn("bob", "My favourite colour is teal"))
            mem.flush(10)
    # one agent is open in this process (a running session), the other is not
    live = AgentMemory("nao_a", mem_cfg, embedder=embedder, chat=None, session_id="s2")
    report = forget_user(mem_cfg.data_dir, "alice")
    assert report.removed == {"nao_a": 2, "nao_b": 2} and report.complete
    assert live.search("vermilion colour favourite", "alice") == []
    assert live.search("vermilion", "alice", mode="lexical") == []
    assert any("teal" in h.text for h in live.search("favourite colour", "bob"))
    live.close()
    for agent in ("nao_a", "nao_b"):
        with AgentMemory(agent, mem_cfg, embedder=embedder, chat=None, session_id="s3") as mem:
            assert mem.records("alice", include_history=True) == []
            assert mem.search("vermilion", "alice") == []
    on_disk = b"".join(p.read_bytes() for p in Path(mem_cfg.data_dir).rglob("*") if p.is_file())
    assert b"vermilion" not in on_disk and b"alice" not in on_disk
    assert b"teal" in on_disk


def test_memory_off_is_the_without_memory_condition(tmp_path: Path, embedder: HashEmbedder) -> None:
    cfg = MemoryConfig(long_term=False, data_dir=str(tmp_path / "m"))
    mem = open_memory("nao_a", cfg, embedder=embedder, chat=scripted_chat(_prefs), session_id="s1")
    assert isinstance(mem, NullMemory)
    mem.remember(_turn("alice", "My favourite colour is purple"))
    assert mem.flush(1) and mem.recall(_obs("alice", "favourite colour?")) == []
    mem.close()
    assert not (tmp_path / "m").exists()


def test_remember_returns_at_once_while_the_model_is_slow(
    mem_cfg: MemoryConfig, embedder: HashEmbedder
) -> None:
    def slow(line: str) -> list[tuple[str, int]]:
        time.sleep(0.3)
        return _prefs(line)

    with AgentMemory("nao_a", mem_cfg, embedder=embedder, chat=scripted_chat(slow), session_id="s1") as mem:
        start = time.perf_counter()
        for n in range(3):
            mem.remember(_turn("alice", f"My favourite number is {n}", n))
        assert time.perf_counter() - start < 0.1
        assert not mem.flush(0.05), "writes should still be pending"
        assert mem.flush(10)
        assert len([r for r in mem.records("alice") if r.kind == "semantic"]) == 3


def test_second_process_cannot_open_the_same_agent(mem_cfg: MemoryConfig, embedder: HashEmbedder) -> None:
    with AgentMemory("nao_a", mem_cfg, embedder=embedder, chat=None, session_id="s"):
        with pytest.raises(MemoryLockedError, match="open in another process"):
            AgentMemory("nao_a", mem_cfg, embedder=embedder, chat=None, session_id="s")


def test_other_embedding_model_is_refused(mem_cfg: MemoryConfig, embedder: HashEmbedder) -> None:
    with AgentMemory("nao_a", mem_cfg, embedder=embedder, chat=None, session_id="s") as mem:
        mem.ingest([MemoryRecord(id="x", kind="episodic", user_id="alice", text="hello there")])
    with pytest.raises(
        EmbeddingMismatchError, match="m2hri memory reembed --data-dir .* --agent nao_a.*'hash-128'"
    ):
        AgentMemory("nao_a", mem_cfg, embedder=HashEmbedder(dim=64), chat=None, session_id="s")


def test_bad_agent_names_are_refused(mem_cfg: MemoryConfig, embedder: HashEmbedder) -> None:
    for name in ("../etc", "a/b", "", ".."):
        with pytest.raises(ValueError, match="cannot name a memory folder"):
            AgentMemory(name, mem_cfg, embedder=embedder, chat=None, session_id="s")


@pytest.mark.parametrize("index", ["auto", "ivf"])
def test_index_switches_with_size_and_stays_correct(
    mem_cfg: MemoryConfig, embedder: HashEmbedder, index: str
) -> None:
    cfg = dataclasses.replace(mem_cfg, index=index, index_switch_at=300)
    recs = [
        MemoryRecord(
            id=f"m{i}", kind="episodic", user_id="alice" if i % 2 else "bob", text=f"note {i} about topic{i}"
        )
        for i in range(800)
    ]
    with AgentMemory("nao_a", cfg, embedder=embedder, chat=None, session_id="s") as mem:
        mem.ingest(recs)
        kinds = mem.stores["episodic"].stats()["index"]
        hits = mem.search("note 401 about topic401", "alice", k=3, mode="dense")
        wrong = mem.search("note 402 about topic402", "alice", k=10)
    assert kinds == ["hnsw" if index == "auto" else "ivf"]
    assert hits[0].id == "m401"
    assert all(h.provenance["user_id"] == "alice" for h in wrong) and "m402" not in [h.id for h in wrong]


def test_reads_stay_correct_during_writes(mem_cfg: MemoryConfig, embedder: HashEmbedder) -> None:
    cfg = dataclasses.replace(mem_cfg, index_switch_at=200, snapshot_every=50)
    mem = AgentMemory("nao_a", cfg, embedder=embedder, chat=None, session_id="s")
    errors: list[str] = []
    stop = threading.Event()

    def writer() -> None:
        for i in range(600):
            mem.ingest(
                [MemoryRecord(id=f"w{i}", kind="episodic", user_id="alice", text=f"entry {i} word{i}")]
            )
            if i % 97 == 0:
                mem.stores["episodic"].delete([f"w{i // 2}"])
        stop.set()

    def reader() -> None:
        while not stop.is_set():
            for h in mem.search("entry word", "alice", k=5):
                i = h.id[1:]
                if h.text != f"entry {i} word{i}":
                    errors.append(f"{h.id} came back with text {h.text!r}")

    threads = [
        threading.Thread(target=writer),
        threading.Thread(target=reader),
        threading.Thread(target=reader),
    ]
    for t in threads:
        t.start()
    for t in threads:
        t.join(60)
    n = len(mem.records("alice"))
    mem.close()
    assert not errors, errors[:3]
    assert n == 600 - 7


def test_large_indexes_reopen_from_a_verified_cache(
    mem_cfg: MemoryConfig, embedder: HashEmbedder, monkeypatch: pytest.MonkeyPatch
) -> None:
    from m2hri_edge.memory.index import VectorIndex

    cfg = dataclasses.replace(mem_cfg, index_switch_at=100)
    recs = [
        MemoryRecord(
            id=f"m{i}", kind="episodic", user_id="alice" if i < 300 else "bob", text=f"note {i} topic{i}"
        )
        for i in range(400)
    ]
    with AgentMemory("nao_a", cfg, embedder=embedder, chat=None, session_id="s") as mem:
        mem.ingest(recs)
        before = [h.id for h in mem.search("note 123 topic123", "alice", k=5, mode="dense")]
    cache = Path(mem_cfg.data_dir) / "nao_a" / "episodic" / "index-cache"
    assert (
        len(list(cache.glob("*.faiss"))) == 2
    )  # alice (300) and bob (100) are HNSW; flat ones are not cached
    added: list[int] = []
    real_add = VectorIndex.add
    monkeypatch.setattr(VectorIndex, "add", lambda self, v: (added.append(len(v)), real_add(self, v))[1])
    with AgentMemory("nao_a", cfg, embedder=embedder, chat=None, session_id="s") as mem:
        assert added == [], "the cached HNSW indexes were rebuilt"
        assert [h.id for h in mem.search("note 123 topic123", "alice", k=5, mode="dense")] == before
        mem.ingest([MemoryRecord(id="new", kind="episodic", user_id="alice", text="note new topicnew")])
        assert mem.search("note new topicnew", "alice", k=1, mode="dense")[0].id == "new"
    # a cache that does not list exactly the rows a rebuild would index is ignored
    rows_file = next(cache.glob("*.rows.npy"))
    np.save(rows_file, np.arange(5))
    added.clear()
    with AgentMemory("nao_a", cfg, embedder=embedder, chat=None, session_id="s") as mem:
        assert added, "a tampered cache was used"
        assert mem.search("note 123 topic123", "alice", k=1, mode="dense")[0].id == "m123"
        mem.forget("alice")
    assert len(list(cache.glob("*.faiss"))) == 1, "the forgotten user's index stayed on disk"


def test_agents_share_one_extraction_per_turn(mem_cfg: MemoryConfig, embedder: HashEmbedder) -> None:
    chat = scripted_chat(_prefs)
    a = AgentMemory("nao_a", mem_cfg, embedder=embedder, chat=chat, session_id="s1")
    b = AgentMemory("nao_b", mem_cfg, embedder=embedder, chat=chat, session_id="s1")
    for mem in (a, b):
        mem.remember(_turn("alice", "My favourite colour is purple"))
        mem.flush(10)
    assert len([c for c in chat.calls if "facts" in c["schema"]["properties"]]) == 1
    assert [r.text for r in a.records("alice") if r.kind == "semantic"] == [
        r.text for r in b.records("alice") if r.kind == "semantic"
    ]
    a.close()
    b.close()


def test_questions_cost_no_extraction_and_invented_values_are_dropped(
    mem_cfg: MemoryConfig, embedder: HashEmbedder
) -> None:
    # a small model asked about "Do you remember my favourite colour?" answered with a colour it made up
    def invent(line: str) -> list[tuple[str, int]]:
        return [("The user's favourite colour is red", 4), ("My favourite food is paella", 4)]

    chat = scripted_chat(invent)
    with AgentMemory("nao_a", mem_cfg, embedder=embedder, chat=chat, session_id="s1") as mem:
        mem.remember(_turn("alice", "Do you remember my favourite colour?", 1))
        mem.flush(10)
        assert not chat.calls, "a turn of questions only states no fact: no model call"
        mem.remember(_turn("alice", "My favourite food is paella. What is yours?", 2))
        mem.flush(10)
        facts = [r.text for r in mem.records("alice") if r.kind == "semantic"]
        episodes = [r for r in mem.records("alice") if r.kind == "episodic"]
    # the question never reaches the model; the fact it states is kept in the third person
    assert chat.calls[-1]["messages"][-1].content == 'The user (alice) said: "My favourite food is paella."'
    assert facts == ["The user's favourite food is paella"]
    assert len(episodes) == 2


def test_recalled_episodes_report_the_users_words_in_the_third_person(
    mem_cfg: MemoryConfig, embedder: HashEmbedder
) -> None:
    with AgentMemory("nao_a", mem_cfg, embedder=embedder, chat=None, session_id="s1") as mem:
        mem.remember(
            MemoryTurn(
                "alice",
                "s1",
                1,
                "I'm Alice and my favourite colour is teal.",
                (("nao_a", "I like teal too."),),
            )
        )
        mem.flush(10)
        hits = mem.recall(_obs("alice", "what colour do I like?"), k=3)
    text = render_hits(hits)
    assert 'Alice said: "This is Alice and Alice\'s favourite colour is teal."' in text
    assert "my favourite" not in text and 'nao_a replied: "I like teal too."' in text


@pytest.mark.parametrize(
    ("said", "reported"),
    [
        ("I spend most weekends on chess.", "Ruth spends most weekends on chess."),
        ("What do I like to do in my free time?", "What does Ruth like to do in Ruth's free time?"),
        (
            "I really love the colour teal, it's my favourite.",
            "Ruth really loves the colour teal, it's Ruth's favourite.",
        ),
        ("I watch films and I study maths.", "Ruth watches films and Ruth studies maths."),
        ("I've got a cat and I don't like dogs.", "Ruth has got a cat and Ruth doesn't like dogs."),
        ("Can you suggest a dinner I would enjoy?", "Can you suggest a dinner Ruth would enjoy?"),
        ("Which animals am I afraid of?", "Which animals is Ruth afraid of?"),
        ("I play chess and I go hiking.", "Ruth plays chess and Ruth goes hiking."),
        ("Call me Ruth. I love teal.", "This is Ruth. Ruth loves teal."),  # not "Call Ruth Ruth."
        (
            "In my free time I love hiking.",
            "In Ruth's free time Ruth loves hiking.",
        ),  # not "Ruthn Ruth's ..."
        ("If it rains, I read. It's fun.", "If it rains, Ruth reads. It's fun."),
    ],
)
def test_reported_speech_names_the_user_and_agrees_with_the_verb(said: str, reported: str) -> None:
    assert third_person(said, "Ruth") == reported


def test_a_name_that_begins_with_i_is_left_whole() -> None:
    # the name put in for "me" was read again as "I" plus the rest: "for Inesnes this afternoon"
    assert third_person("Suggest a hobby activity for me this afternoon.", "Ines") == \
        "Suggest a hobby activity for Ines this afternoon."
    assert third_person("Is it me? I think so.", "Ivan") == "Is it Ivan? Ivan thinks so."


def test_recalled_facts_name_the_user_and_come_before_episodes() -> None:
    hits = [MemoryHit('ruth said: "I spend weekends on chess."', "episodic", 0.9, {"user_id": "ruth"}),
            MemoryHit("The user's favourite colour is teal", "semantic", 0.5, {"user_id": "ruth"}),
            MemoryHit("The user has a cat", "semantic", 0.4, {"user_id": "user-7"})]
    assert render_hits(hits).splitlines() == [
        "- (fact) Ruth's favourite colour is teal",
        "- (fact) user-7 has a cat",  # an id that is not a plain name is shown as it is
        '- (episode) Ruth said: "Ruth spends weekends on chess."',
    ]


def test_a_fact_that_names_the_user_is_kept_and_makes_its_episode_memorable(mem_cfg: MemoryConfig,
                                                                            embedder: HashEmbedder) -> None:
    """The 1.5B wrote "Diego loves chess" for "In my free time I love chess." and rated the turn 1: the fact
    was dropped as ungrounded ("diego" was a new word) and the episode stored with importance 0."""
    def by_name(line: str) -> list[tuple[str, int]]:
        return [("Diego loves chess", 3), ("Diego's brother plays golf", 3)]

    chat = ReplayChat(
        responder=lambda messages, schema: json.dumps(
            {
                "facts": [{"fact": f, "importance": i} for f, i in by_name(messages[-1].content)],
                "episode_importance": 1,
            }
        )
    )
    with AgentMemory("nao_a", mem_cfg, embedder=embedder, chat=chat, session_id="s1") as mem:
        mem.remember(_turn("diego", "In my free time I love chess."))
        mem.flush(10)
        facts = [r.text for r in mem.records("diego") if r.kind == "semantic"]
        episode = next(r for r in mem.records("diego") if r.kind == "episodic")
    assert facts == ["Diego loves chess"]  # the brother and the golf are still new words: dropped
    assert episode.importance == 0.5  # the fact's importance, not the model's 1 for the turn
