"""Addressee items as the model and the coordinator fit read them: the named two-way items, context names."""

from __future__ import annotations

import gzip
import json
from pathlib import Path

from m2hri_edge.coordination.addressee_data import (
    day_logs,
    example_from_row,
    load_training_examples,
    named_two_way_rows,
)


def _row(i: int, text: str, addressee: str, context: list[tuple[str, str]], explicit: bool = True) -> dict:
    others = list(dict.fromkeys(s for s, _ in context if s != "ann"))
    return {
        "id": f"day{i}:50",  # a day each: no item sees another's lines
        "context": [{"speaker": s, "text": t} for s, t in context],
        "speaker": "ann",
        "text": text,
        "candidates": others,
        "addressee": addressee,
        "explicit": explicit,
    }


WINDOW = [
    ("bob", "ann: did the driver load?"),
    ("cat", "anyone tried wayland here"),
    ("dan", "cat, yes it works"),
    ("ann", "bob: not yet"),
    ("cat", "dan: thanks"),
]


def test_a_reply_that_named_its_addressee_becomes_a_two_way_item_without_any_opening_name() -> None:
    rows = [_row(0, "Bob: try modprobe", "bob", WINDOW), _row(1, "cat: ok", "cat", WINDOW)]
    item, _ = named_two_way_rows(rows)
    assert item["text"] == "try modprobe"
    assert item["candidates"] == ["bob", "cat"]  # the addressee and the most recent other speaker
    assert item["addressee"] == "bob"
    # dan is not a candidate, so his lines go; every kept line loses its opening vocative
    assert [(c["speaker"], c["text"]) for c in item["context"]] == [
        ("bob", "did the driver load?"),
        ("cat", "anyone tried wayland here"),
        ("ann", "not yet"),
        ("cat", "thanks"),
    ]


def test_when_the_addressee_spoke_last_the_other_candidate_is_the_next_most_recent() -> None:
    _, item = named_two_way_rows([_row(0, "bob: ok", "bob", WINDOW), _row(1, "cat: great", "cat", WINDOW)])
    assert item["candidates"] == ["cat", "dan"]


def test_replies_that_do_not_open_with_the_addressees_name_are_not_used() -> None:
    rows = [
        _row(0, "try modprobe", "bob", WINDOW, explicit=False),
        _row(1, "ask bob: he knows", "bob", WINDOW),  # named, not as the opening vocative
        _row(2, "dan: hi", "dan", [("dan", "hello"), ("ann", "hey")]),  # no other speaker to choose
    ]
    assert named_two_way_rows(rows) == []


def test_the_most_recent_speaker_is_the_addressee_in_about_half_of_the_items() -> None:
    """The larger side is thinned by a hash of the id; with one side empty nothing is left."""
    rows = [_row(i, "cat: ok" if i % 4 == 0 else "bob: ok", "cat" if i % 4 == 0 else "bob", WINDOW)
            for i in range(400)]
    items = named_two_way_rows(rows)
    recent = sum(it["addressee"] == "cat" for it in items)  # cat spoke last in every window
    assert recent == 100  # the smaller side is kept whole
    assert 70 <= len(items) - recent <= 130  # the larger side is thinned to about its size
    assert named_two_way_rows([_row(0, "bob: ok", "bob", WINDOW)]) == []


def test_context_names_can_be_stripped_from_the_lines_the_model_reads() -> None:
    row = _row(0, "bob: try modprobe", "bob", WINDOW)
    kept = example_from_row(row, "irc")
    stripped = example_from_row(row, "irc", context_vocatives=False)
    assert kept is not None and stripped is not None
    assert kept.lines[0] == ("ann: did the driver load?",)
    assert stripped.lines[0] == ("did the driver load?",)
    assert stripped.reply == kept.reply == "try modprobe"


def test_the_training_examples_can_include_the_named_two_way_items(tmp_path: Path) -> None:
    irc = [_row(0, "bob: try modprobe", "bob", WINDOW), _row(1, "cat: ok", "cat", WINDOW)]
    for name, rows in (("addressee_irc_train.jsonl.gz", irc),
                       ("addressee_2way_train.jsonl.gz", [])):
        with gzip.open(tmp_path / name, "wt", encoding="utf-8") as fh:
            fh.writelines(json.dumps(r) + "\n" for r in rows)
    assert [e.kind for e in load_training_examples(tmp_path)] == ["irc", "irc"]
    examples = load_training_examples(tmp_path, named_two_way=True)
    assert [e.kind for e in examples] == ["irc", "irc", "named_two_way", "named_two_way"]
    assert [len(e.lines) for e in examples[2:]] == [2, 2] and [e.target for e in examples[2:]] == [0, 0]


def test_the_context_is_the_three_speakers_lines_from_the_days_log_not_only_the_items_window() -> None:
    early = {"id": "d:10", "context": [{"speaker": "bob", "text": "ann: my grub is broken"}],
             "speaker": "ann", "text": "bob: which version?", "candidates": ["bob"], "addressee": "bob"}
    window = [{"speaker": "eve", "text": f"chatter {k}"} for k in range(12)] + [
        {"speaker": "cat", "text": "try the live cd"}]
    late = {"id": "d:24", "context": window, "speaker": "ann", "text": "bob: reinstall grub then",
            "candidates": ["bob", "cat", "eve"], "addressee": "bob", "explicit": True}
    other = {**late, "id": "d:25", "text": "cat: ok", "addressee": "cat"}  # the recent side of the balance
    assert day_logs([early, late])["d"][9] == ("bob", "ann: my grub is broken")
    item = next(r for r in named_two_way_rows([early, late, other]) if r["id"] == "d:24:named")
    assert item["candidates"] == ["bob", "cat"]
    assert [(c["speaker"], c["text"]) for c in item["context"]] == [
        ("bob", "my grub is broken"), ("ann", "which version?"), ("cat", "try the live cd")]
