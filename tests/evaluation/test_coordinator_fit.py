"""`m2hri train coordinator`: the address weights fitted on the training data's validation days only.

A synthetic training folder (the reply repeats the addressee's words) and the hash embedder: seconds.
"""

from __future__ import annotations

import gzip
import json
import random
from pathlib import Path

import pytest

from m2hri_edge.cli import main
from m2hri_edge.coordination.addressee_data import DataError, is_validation
from m2hri_edge.coordination.scoring import ScoreModel
from m2hri_edge.evaluation.coordinator_fit import load_validation_cases, strip_leading_names

REPO = Path(__file__).resolve().parents[2]

SHIPPED = REPO / "configs" / "coordinator_weights.toml"
VALIDATION_DAYS = ["day7", "day11", "day29", "day50", "day66", "day76"]
TRAINING_DAYS = ["day0", "day1", "day2"]
WORDS = ["kernel", "driver", "grub", "wifi", "sound", "mount", "proxy", "ssh", "cron", "swap", "xorg", "dpkg"]


def _item(day: str, i: int, n_candidates: int) -> dict:
    rng = random.Random(f"{day}{i}{n_candidates}")
    cands = rng.sample(["alice", "bob", "carol", "dave"], n_candidates)
    target = cands[i % n_candidates]
    topic = {c: rng.sample(WORDS, 2) for c in cands}
    context = [{"speaker": c, "text": f"my {topic[c][0]} and {topic[c][1]} broke"} for c in cands]
    rng.shuffle(context)
    return {
        "id": f"{day}:{i}",
        "context": context,
        "speaker": "user",
        "text": f"try reinstalling the {topic[target][0]} {topic[target][1]}",
        "candidates": cands,
        "addressee": target,
        "explicit": False,
    }


def _folder(root: Path) -> Path:
    root.mkdir()
    for name, n in (("addressee_irc_train.jsonl.gz", 3), ("addressee_2way_train.jsonl.gz", 2)):
        rows = [_item(d, i, n) for d in VALIDATION_DAYS + TRAINING_DAYS for i in range(8)]
        with gzip.open(root / name, "wt", encoding="utf-8") as fh:
            fh.writelines(json.dumps(r) + "\n" for r in rows)
    return root


@pytest.fixture
def config(tmp_path: Path) -> Path:
    text = (REPO / "configs" / "twin-ci.toml").read_text(encoding="utf-8")
    text = text.replace('backend = "numpy"', 'backend = "hash"').replace(
        'addressee_model = "addressee-minilm"', 'addressee_model = ""'
    )
    assert 'backend = "hash"' in text and 'addressee_model = ""' in text
    path = tmp_path / "hash.toml"
    path.write_text(text, encoding="utf-8")
    return path


def test_only_validation_days_are_read(tmp_path: Path) -> None:
    assert all(is_validation(d) for d in VALIDATION_DAYS) and not any(is_validation(d) for d in TRAINING_DAYS)
    cases = load_validation_cases(_folder(tmp_path / "train"), two_way="implicit")
    assert {c.group for c in cases} == set(VALIDATION_DAYS)
    assert len(cases) == 2 * 8 * len(VALIDATION_DAYS) and {c.task for c in cases} == {"irc", "two_way"}


def test_the_fit_keeps_the_respond_part_and_learns_the_address_part(
    tmp_path: Path, config: Path, capsys
) -> None:
    out, figures = tmp_path / "w.toml", tmp_path / "fit.json"
    rc = main(
        [
            "train",
            "coordinator",
            "--data",
            str(_folder(tmp_path / "train")),
            "--out",
            str(out),
            "--config",
            str(config),
            "--base-weights",
            str(SHIPPED),
            "--json",
            str(figures),
            "--two-way",
            "implicit",
        ]
    )
    assert rc == 0
    base, fitted = ScoreModel.load(SHIPPED), ScoreModel.load(out)
    assert (
        fitted.respond == base.respond and fitted.tau == base.tau and fitted.respond_bias == base.respond_bias
    )
    assert fitted.address["overlap"] > 1.0 and fitted.address["named"] == 2.0  # the prior, not fitted
    report = json.loads(figures.read_text())["with_model"]
    assert report["items"] == 96 and report["days"] == len(VALIDATION_DAYS)
    assert report["check"]["two_way"]["combination_out_of_fold"] > 0.9 and report["all_ok"]
    assert fitted.provenance["respond_and_tau_from"] == str(SHIPPED)
    # where the kept respond part was fitted travels with it
    base_origin = base.provenance.get("respond_and_tau_fitted_by", base.provenance["fitted_by"])
    assert fitted.provenance["respond_and_tau_fitted_by"] == base_origin
    assert "(two-way items: implicit)" in fitted.provenance["data"]
    assert "two_way combination" in capsys.readouterr().err


@pytest.mark.parametrize(
    "args, message",
    [
        (["--data", "NOWHERE"], "is not a folder"),
        (["--limit", "0"], "--limit must be at least 1"),
        (
            ["--base-weights", "NOWHERE.toml"],
            "--base-weights: NOWHERE.toml: no such coordinator weights file",
        ),
    ],
)
def test_bad_arguments_are_one_clear_line_and_exit_2(tmp_path, config, capsys, args, message) -> None:
    folder = str(_folder(tmp_path / "train"))
    base = ["--data", folder, "--out", str(tmp_path / "w.toml"), "--config", str(config)]
    assert main(["train", "coordinator", *base, *args]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert not (tmp_path / "w.toml").exists()


def test_two_way_lines_can_lose_their_opening_vocatives_as_in_the_two_way_eval_set(tmp_path: Path) -> None:
    folder = _folder(tmp_path / "train")
    kept = load_validation_cases(folder, two_way="implicit")
    stripped = load_validation_cases(folder, two_way="implicit", two_way_vocatives=False)
    assert [c.context for c in kept if c.task == "irc"] == [c.context for c in stripped if c.task == "irc"]
    assert strip_leading_names("Bob, alice: try the kernel", ["alice", "bob"]) == "try the kernel"
    assert strip_leading_names("ask alice: she knows", ["alice"]) == "ask alice: she knows"  # not opening
    assert strip_leading_names("alice:", ["alice"]) == "alice:"  # nothing else left: kept


def test_vocatives_in_two_way_lines_are_removed_from_the_context_and_the_reply(tmp_path: Path) -> None:
    root = tmp_path / "train"
    root.mkdir()
    row = {
        "id": "day7:1",
        "context": [{"speaker": "alice", "text": "bob: my wifi broke"}],
        "speaker": "bob",
        "text": "alice, reload the driver",
        "candidates": ["alice", "carol"],
        "addressee": "alice",
    }
    for name in ("addressee_irc_train.jsonl.gz", "addressee_2way_train.jsonl.gz"):
        with gzip.open(root / name, "wt", encoding="utf-8") as fh:
            fh.write(json.dumps(row) + "\n")
    irc, two_way = load_validation_cases(root, two_way="implicit", two_way_vocatives=False)
    assert irc.context == (("alice", "bob: my wifi broke"),) and irc.text == "alice, reload the driver"
    assert two_way.context == (("alice", "my wifi broke"),) and two_way.text == "reload the driver"


def test_the_two_way_items_can_be_the_irc_replies_that_named_their_addressee(tmp_path: Path) -> None:
    root = tmp_path / "train"
    root.mkdir()
    window = [{"speaker": "alice", "text": "bob: my wifi broke"}, {"speaker": "carol", "text": "hi all"}]
    rows = [
        {"id": "day7:1", "context": window, "speaker": "bob", "text": "alice: reload the driver",
         "candidates": ["alice", "carol"], "addressee": "alice", "explicit": True},
        {"id": "day7:2", "context": window, "speaker": "bob", "text": "carol: hello",
         "candidates": ["alice", "carol"], "addressee": "carol", "explicit": True},
        {"id": "day0:3", "context": window, "speaker": "bob", "text": "carol: hey",  # a training day
         "candidates": ["alice", "carol"], "addressee": "carol", "explicit": True},
    ]
    with gzip.open(root / "addressee_irc_train.jsonl.gz", "wt", encoding="utf-8") as fh:
        fh.writelines(json.dumps(r) + "\n" for r in rows)
    with gzip.open(root / "addressee_2way_train.jsonl.gz", "wt", encoding="utf-8") as fh:
        fh.write(json.dumps({**rows[0], "id": "day7:9", "explicit": False}) + "\n")
    named = load_validation_cases(root)  # the default
    assert [c.task for c in named] == ["irc", "irc", "two_way", "two_way"]
    assert [c.text for c in named if c.task == "two_way"] == ["reload the driver", "hello"]
    assert named[2].context == (("alice", "my wifi broke"), ("carol", "hi all")) and named[2].group == "day7"
    assert [c.task for c in load_validation_cases(root, two_way="both")].count("two_way") == 3
    with pytest.raises(ValueError, match="two_way must be one of"):
        load_validation_cases(root, two_way="all")


def test_a_malformed_item_beyond_the_limit_is_still_a_clear_error(tmp_path: Path) -> None:
    """The named items are made from every validation-day item, not only the first --limit ones."""
    root = _folder(tmp_path / "train")
    with gzip.open(root / "addressee_irc_train.jsonl.gz", "at", encoding="utf-8") as fh:
        fh.write(json.dumps({"id": "day7:99", "text": "alice: hi", "addressee": "alice"}) + "\n")
    with pytest.raises(DataError, match="addressee_irc_train.jsonl.gz: an item lacks 'speaker'"):
        load_validation_cases(root, limit=1)
