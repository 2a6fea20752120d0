"""`m2hri eval coordination` on a --limit slice of the real dev data, with the real MiniLM embedder.

Skips when ../shared/eval/coordination is absent (a fresh clone has no evaluation data).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from m2hri_edge.cli import main
from m2hri_edge.coordination.addressee_model import load_addressee_model
from m2hri_edge.coordination.scoring import ScoreModel

from .conftest import CI_CONFIG, _resolve

DATA = Path(__file__).resolve().parents[3] / "shared" / "eval" / "coordination"


@pytest.fixture(scope="module")
def slice_run(tmp_path_factory):
    if not DATA.is_dir():
        pytest.skip(f"{DATA} is absent: the coordination dev data is not part of the repository")
    _resolve("all-minilm-l6-v2")
    load_addressee_model("addressee-minilm")  # committed: installs from the repository when it is not yet
    out = tmp_path_factory.mktemp("coord")
    figures, weights = out / "figures.json", out / "w.toml"
    rc = main(["eval", "coordination", "--data", str(DATA), "--config", str(CI_CONFIG), "--limit", "40",
               "--fit", "--out", str(weights), "--json", str(figures), "--latency-turns", "20"])
    assert rc == 0
    return json.loads(figures.read_text()), weights


@pytest.mark.model
def test_eval_reports_every_measure_beside_the_baselines(slice_run):
    figures, _ = slice_run
    assert figures["turns"] == 120 and figures["limit"] == 40
    two_way = figures["two_way"]
    outcome = two_way["coordinator"]
    assert outcome["n"] == 40
    assert sum(outcome[k] for k in ("right_only", "overlap", "neither", "wrong")) == pytest.approx(1.0)
    assert set(two_way["baselines"]) >= {
        "both_always_answer",
        "random_robot",
        "most_recent_speaker",
        "similarity_only",
    }
    irc = figures["irc"]
    assert irc["explicit"]["n"] + irc["implicit"]["n"] == 40
    # the rule layer answers named turns: on real IRC turns
    # that name their addressee it must beat chance by far
    assert irc["explicit"]["right_only"] > 0.9
    hospital = figures["hospital"]
    assert hospital["coordinator"]["n"] == 40
    assert [row["tau"] for row in hospital["tau_sweep"]] == sorted(
        row["tau"] for row in hospital["tau_sweep"]
    )
    recalls = [row["answer_recall"] for row in hospital["tau_sweep"]]
    assert recalls == sorted(recalls, reverse=True)  # a higher tau never answers more turns
    assert hospital["baselines"]["always_answer"]["answer_recall"] == 1.0
    assert hospital["baselines"]["always_answer"]["interruption_rate"] == 1.0


@pytest.mark.model
def test_the_trained_model_is_reported_beside_the_old_coordinator(slice_run):
    figures, _ = slice_run
    side = figures["issue28"]
    assert set(side) >= {
        "with_model_out_of_fold",
        "old_coordinator_out_of_fold",
        "shipped_weights",
        "model_alone",
        "single_feature_check",
        "outcomes",
        "decide_latency_two_robots",
    }
    for section in ("with_model_out_of_fold", "old_coordinator_out_of_fold", "shipped_weights"):
        assert set(side[section]) >= {"two_way_right_only", "irc_implicit_right_only", "irc_named_right_only"}
    check = side["single_feature_check"]
    assert set(check) == {"two_way", "irc", "irc_implicit", "hospital", "all_ok"}
    assert check["all_ok"] == all(v["ok"] for k, v in check.items() if k != "all_ok")
    for task, shares in side["outcomes"].items():
        kinds = {k: v for k, v in shares.items() if k != "n" and not k.endswith("_warranted")}
        assert shares["n"] == 40 and sum(kinds.values()) == pytest.approx(1.0), task
        assert set(kinds) <= {"answer", "silent", "wait", "unclear", "to_group"}
    assert side["decide_latency_two_robots"]["turns"] == 20


@pytest.mark.model
def test_fit_writes_weights_the_coordinator_loads(slice_run):
    figures, weights = slice_run
    model = ScoreModel.load(weights)
    assert model.tau == pytest.approx(figures["fitted"]["tau"])
    assert model.provenance["fitted_by"] == "m2hri eval coordination --fit --limit 40"
    assert model.address["named"] == 2.0  # a prior, never fitted on the name-stripped corpus


def test_missing_data_folder_is_a_clear_error(tmp_path, capsys):
    assert main(["eval", "coordination", "--data", str(tmp_path / "nowhere")]) == 2
    assert "not a folder" in capsys.readouterr().err
    assert main(["eval", "coordination", "--data", str(tmp_path)]) == 2
    assert "holds none of addressee_2way_dev.jsonl" in capsys.readouterr().err
