"""`m2hri eval coordination` on the user's own files (any names) and on given weights, without refitting.

Tiny synthetic sets in the dev data's formats and the hash embedder: no model, a second or two a run.
"""

from __future__ import annotations

import json
import random
from pathlib import Path

import pytest

from m2hri_edge.cli import main

from .eval_runs import run_eval, write

REPO = Path(__file__).resolve().parents[2]
SHIPPED = REPO / "configs" / "coordinator_weights.toml"
REAL = REPO.parent / "shared" / "eval" / "coordination"
NAMES = ["alice", "bob", "carol", "dave"]


def _item(i: int, n_candidates: int) -> dict:
    rng = random.Random(i)
    cands = rng.sample(NAMES, n_candidates)
    context = [{"speaker": rng.choice(cands), "text": f"line {j} about topic {i % 3}"} for j in range(3)]
    return {
        "id": f"day{i % 6}:{i}",
        "context": context,
        "speaker": "user",
        "text": f"a reply on topic {i % 3}",
        "candidates": cands,
        "addressee": cands[i % n_candidates],
        "explicit": i % 4 == 0,
    }


def _jsonl(path: Path, rows: list[dict]) -> Path:
    path.write_text("".join(json.dumps(r) + "\n" for r in rows), encoding="utf-8")
    return path


def _dialogue(path: Path, n: int = 9) -> Path:
    lines = ["01 ARI->Pat+Com: Hello, how can I help? @-$"]
    for k in range(2, n):
        who, other = ("Pat", "Com") if k % 2 else ("Com", "Pat")
        to = "ARI" if k % 3 == 0 else other
        lines.append(f"{k:02d} {who}->{to}: could you tell me about {k}? @G(x)$")
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


@pytest.fixture
def files(tmp_path: Path) -> dict[str, Path]:
    folder = tmp_path / "talks"
    folder.mkdir()
    _dialogue(folder / "first.txt")
    _dialogue(folder / "second.txt", 12)
    return {
        "two_way": _jsonl(tmp_path / "my pairs.data", [_item(i, 2) for i in range(12)]),
        "irc": _jsonl(tmp_path / "links.json", [_item(i, 3) for i in range(10)]),
        "hospital": folder,
    }


def _run(config: Path, tmp_path: Path, *args: str) -> tuple[int, dict | None]:
    return run_eval(tmp_path, "coordination", "--config", str(config), "--latency-turns", "3", *args)


def _all_sets(files: dict[str, Path]) -> list[str]:
    """The three file options, each naming its file of ``files``."""
    two_way, irc, hospital = (str(files[k]) for k in ("two_way", "irc", "hospital"))
    return ["--two-way", two_way, "--irc", irc, "--hospital", hospital]


def test_files_of_any_name_are_read_and_scored(hash_config, files, tmp_path) -> None:
    rc, figures = _run(hash_config, tmp_path, *_all_sets(files))
    assert rc == 0 and figures is not None
    assert figures["inputs"] == {k: str(v) for k, v in files.items()} and figures["skipped"] == []
    assert figures["two_way"]["coordinator"]["n"] == 12
    assert figures["irc"]["explicit"]["n"] + figures["irc"]["implicit"]["n"] == 10
    # the people's turns; ARI only opens each dialogue
    assert figures["hospital"]["coordinator"]["n"] == 7 + 10


def test_an_explicit_file_overrides_the_folder_and_a_missing_set_is_skipped(
    hash_config, files, tmp_path, capsys
) -> None:
    data = tmp_path / "data"
    data.mkdir()
    _jsonl(data / "addressee_2way_dev.jsonl", [_item(i, 2) for i in range(4)])
    rc, figures = _run(
        hash_config, tmp_path, "--data", str(data), "--hospital", str(files["hospital"] / "first.txt")
    )
    assert rc == 0 and figures is not None
    assert figures["two_way"]["coordinator"]["n"] == 4 and "irc" not in figures
    assert figures["hospital"]["coordinator"]["n"] == 7  # one dialogue file, not the folder
    assert figures["skipped"] == [f"irc: no addressee_irc_dev.jsonl in {data} (--irc FILE gives it)"]
    assert "skipped irc: no addressee_irc_dev.jsonl" in capsys.readouterr().err
    rc, figures = _run(hash_config, tmp_path, "--data", str(data), "--two-way", str(files["two_way"]))
    assert rc == 0 and figures is not None and figures["two_way"]["coordinator"]["n"] == 12


def _locomo(path: Path) -> Path:
    path.write_text(
        json.dumps([{"qa": [], "conversation": {"speaker_a": "A"}, "sample_id": "c1"}]), encoding="utf-8"
    )
    return path


@pytest.mark.parametrize(
    "option, make, message",
    [
        ("--two-way", lambda d: d / "nowhere.jsonl", "--two-way {p}: no such file"),
        (
            "--two-way",
            lambda d: _locomo(d / "locomo.json"),
            "{p}: line 1: expected a JSON object (one addressee item a "
            "line), got a JSON list; the file is one JSON document",
        ),
        (
            "--irc",
            lambda d: (_jsonl(d / "x.jsonl", [_item(0, 3)]), (d / "x.jsonl").open("a").write("{oops\n"))[0],
            "{p}: line 2: not JSON",
        ),
        (
            "--irc",
            lambda d: _jsonl(
                d / "x.jsonl", [_item(0, 3), {k: v for k, v in _item(1, 3).items() if k != "addressee"}]
            ),
            "{p}: line 2: the addressee item lacks 'addressee'",
        ),
        (
            "--two-way",
            lambda d: _jsonl(d / "x.jsonl", [_item(0, 2), _item(1, 3)]),
            "{p}: line 2: a two-way item has two candidates, this one 3 (an IRC reply-link file? give it "
            "with --irc)",
        ),
        (
            "--two-way",
            lambda d: _jsonl(d / "x.jsonl", [{**_item(0, 2), "addressee": "zed"}]),
            "{p}: line 1: addressee 'zed' is not among the candidates",
        ),
        (
            "--hospital",
            lambda d: _jsonl(d / "talk.txt", [_item(0, 2)]),
            "{p}: no line reads 'NN Speaker->Addressee",
        ),
        ("--data", lambda d: _jsonl(d / "x.jsonl", [_item(0, 2)]), "--data {p}: not a folder"),
    ],
)
def test_wrong_input_is_one_clear_line_and_exit_2(
    hash_config, tmp_path, capsys, option, make, message
) -> None:
    path = make(tmp_path)
    rc, figures = _run(hash_config, tmp_path, option, str(path))
    err = capsys.readouterr().err
    assert rc == 2 and figures is None
    assert f"error: {message.format(p=path)}" in err and "Traceback" not in err


def test_nothing_given_names_the_options(hash_config, tmp_path, capsys) -> None:
    assert _run(hash_config, tmp_path)[0] == 2
    assert "give --data DIR or a file with --two-way, --irc, --hospital" in capsys.readouterr().err


def _weights(tmp_path: Path, *, tau: float | None = None, **address: float) -> Path:
    """The shipped weights with ``tau`` and the given address weights changed."""
    from dataclasses import replace

    from m2hri_edge.coordination.scoring import ScoreModel

    shipped = ScoreModel.load(SHIPPED)
    path = tmp_path / "w.toml"
    tau = shipped.tau if tau is None else tau
    replace(shipped, tau=tau, address={**shipped.address, **address}).save(path)
    return path


def _edited(tmp_path: Path, old: str, new: str) -> Path:
    """The shipped weights file with one piece of its text replaced."""
    text = SHIPPED.read_text(encoding="utf-8")
    assert old in text
    return write(tmp_path / "w.toml", text.replace(old, new, 1))


def test_given_weights_score_as_the_configs_weights_file_does(hash_config, files, tmp_path) -> None:
    sets = _all_sets(files)
    rc, figures = _run(hash_config, tmp_path, *sets, "--weights", str(SHIPPED))
    assert rc == 0 and figures is not None
    given, shipped = figures["given_weights"], figures["issue28"]["shipped_weights"]
    assert given["file"] == str(SHIPPED) and given["refit"] is False
    assert given["headline"] == {
        k: v for k, v in shipped.items() if k not in ("file", "in_sample", "uses_addressee_model")
    }
    assert "two_way" in figures and "issue28" in figures  # the out-of-fold refit ran beside them
    # the file is what decides: a tau no turn reaches silences the robot on every turn
    unreachable = _weights(tmp_path, tau=1.0)
    rc, strict = _run(hash_config, tmp_path, *sets, "--weights", str(unreachable), "--no-refit")
    assert rc == 0 and strict is not None
    assert strict["given_weights"]["hospital"]["coordinator"]["answer_recall"] == 0.0
    assert given["hospital"]["coordinator"]["answer_recall"] > 0.0


def test_no_refit_scores_only_the_weights(hash_config, files, tmp_path, capsys) -> None:
    hospital, two_way = str(files["hospital"]), str(files["two_way"])
    rc, figures = _run(hash_config, tmp_path, "--hospital", hospital, "--two-way", two_way, "--no-refit")
    assert rc == 0 and figures is not None
    assert not {"two_way", "hospital", "issue28", "fitted", "folds"} & set(figures)
    given = figures["given_weights"]
    assert Path(given["file"]).name == "coordinator_weights.toml"  # the config's weights_file
    assert given["two_way"]["coordinator"]["n"] == 12 and "irc" not in given
    argv = ["eval", "coordination", "--config", str(hash_config), "--hospital", hospital]
    assert main([*argv, "--no-refit", "--fit"]) == 2
    assert "--no-refit fits nothing" in capsys.readouterr().err


@pytest.mark.parametrize(
    "make, message",
    [
        (lambda d: d / "none.toml", "no such coordinator weights file"),
        (lambda d: write(d / "w.toml", "[model\ntau = 1"), "not TOML"),
        (lambda d: _edited(d, "respond_bias = 0.260469\n", ""), "no key 'respond_bias'"),
        (lambda d: _edited(d, "\nsim_margin =", "\nsim_marginal ="), "unknown feature 'sim_marginal'"),
    ],
)
def test_a_bad_weights_file_is_a_clear_error(hash_config, files, tmp_path, capsys, make, message) -> None:
    path = make(tmp_path)
    rc, figures = _run(hash_config, tmp_path, "--hospital", str(files["hospital"]), "--weights", str(path))
    err = capsys.readouterr().err
    assert rc == 2 and figures is None
    assert f"error: --weights: {path}: " in err and message in err and "Traceback" not in err


@pytest.mark.skipif(not REAL.is_dir(), reason=f"{REAL} is absent: the dev data is not part of the repository")
def test_the_real_files_read_under_explicit_options(hash_config, tmp_path) -> None:
    rc, figures = _run(
        hash_config,
        tmp_path,
        "--two-way",
        str(REAL / "addressee_2way_dev.jsonl"),
        "--irc",
        str(REAL / "addressee_irc_dev.jsonl"),
        "--hospital",
        str(REAL / "hri_hospital_dev"),
        "--limit",
        "5",
        "--no-refit",
        "--weights",
        str(SHIPPED),
    )
    assert rc == 0 and figures is not None and figures["turns"] == 15
    assert {t: figures["given_weights"][t]["coordinator"]["n"] for t in ("two_way", "hospital")} == {
        "two_way": 5,
        "hospital": 5,
    }


def test_no_refit_puts_the_given_weights_beside_the_shipped_ones_and_checks_single_features(
        hash_config, files, tmp_path, capsys) -> None:
    sets = ["--two-way", str(files["two_way"]), "--irc", str(files["irc"]),
            "--hospital", str(files["hospital"])]
    other = _weights(tmp_path, sim=-3.0)
    rc, figures = _run(hash_config, tmp_path, *sets, "--weights", str(other), "--no-refit")
    assert rc == 0 and figures is not None
    side = figures["side_by_side"]
    assert side["given"]["file"] == str(other)
    assert Path(side["shipped"]["file"]).name == "coordinator_weights.toml"
    assert {k: v for k, v in side["given"].items() if k != "file"} != {
        k: v for k, v in side["shipped"].items() if k != "file"}  # each file decided its own turns
    assert set(side["check"]) == {"two_way", "irc", "hospital"}
    assert figures["given_weights"]["decide_latency_two_robots"]["turns"] == 3  # --latency-turns 3
    shares = figures["given_weights"]["outcomes"]["two_way"]
    kinds = ("answer", "wait", "unclear", "to_group", "silent")
    assert shares["n"] == 12 and sum(v for k, v in shares.items() if k in kinds) == pytest.approx(1.0)
    for task, check in side["check"].items():
        assert isinstance(check["ok"], bool) and check["best_single_feature"], task
    err = capsys.readouterr().err
    for task in ("two_way", "irc", "hospital"):
        assert f"check combination >= best single feature, {task}: " in err
