"""`m2hri bench loop --ablate` on the real 135M model through the whole twin-ci chain."""

from __future__ import annotations

import json

import pytest

from m2hri_edge.cli import main

from .conftest import CI_CONFIG, PLUMBING, _resolve

pytestmark = [pytest.mark.model, pytest.mark.slow]


def test_bench_loop_reports_each_latency_measure_switched_off(tmp_path, capsys):
    _resolve(PLUMBING)
    out = tmp_path / "bench.json"
    assert main(["bench", "loop", "--config", str(CI_CONFIG), "--model", PLUMBING, "--rounds", "1",
                 "--limit", "2", "--ablate", "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    assert report["turns"] == 2 and report["stream"] and report["turn_cue"] and report["speech_first"]
    # the first two demo turns name a robot: the split by decision rule sees them as "named" (the plumbing
    # model's second reply may be dropped whole as an echo of the first robot's, so at least one is timed)
    assert report["stages_s"]["cue_named"]["n"] == 2 and "cue_other" not in report["stages_s"]
    assert (
        report["stages_s"]["first_action_named"]["n"] >= 1 and "first_action_other" not in report["stages_s"]
    )
    assert report["stages_s"]["cue"]["p50"] < report["stages_s"]["first_action"]["p50"]
    variants = report["ablations"]
    assert len(variants) == 8 and report["checked_greedy"]
    stock = next(v for label, v in variants.items() if label.startswith("stock grammar sampler"))
    assert not stock["checked_greedy"] and stock["turns"] == 2
    assert not variants["no speech-first opening in the prompt"]["speech_first"]
    assert not variants["no streaming (whole policy, then execute)"]["stream"]
    assert "cue" not in variants["no turn-taking cue"]["stages_s"]
    assert all(v["turns"] == 2 for v in variants.values())
    table = capsys.readouterr().err
    assert "| everything on |" in table and "| no KV prompt cache |" in table


def test_bench_loop_only_refuses_a_variant_that_does_not_exist_before_loading_anything(capsys):
    assert main(["bench", "loop", "--config", str(CI_CONFIG), "--ablate", "--only", "no such measure"]) == 2
    err = capsys.readouterr().err
    assert "matches no variant" in err and "no speech-first opening in the prompt" in err
