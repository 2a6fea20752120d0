"""A scripted WAV scenario through the whole loop: speech + camera -> perception -> coordinator -> agents.

The recognizer (whisper-tiny-en, from the config) and the cue extractor are real; the chat model is the replay
fake so the test is fast and deterministic (the real-LLM loop is the session's own integration test).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from m2hri_edge.evaluation.wer import word_error_rate
from m2hri_edge.perception import Perception

pytestmark = pytest.mark.model
REPO = Path(__file__).resolve().parents[2]


def test_wav_scenario_runs_through_the_loop(installed_model, speech_index, tmp_path):
    pytest.importorskip("cv2")
    image = pytest.importorskip("PIL.Image")
    session_mod = pytest.importorskip(
        "m2hri_edge.session", reason="the session stage is not in this checkout"
    )
    from m2hri_edge.config import load_config
    from m2hri_edge.scenario import load_scenario

    cfg = load_config(REPO / "configs" / "twin-ci.toml").with_overrides(
        llm={"backend": "replay"}, embed={"backend": "hash"}
    )
    scenario = load_scenario(
        REPO / "tests" / "fixtures" / "scenarios" / "wav_turns.yaml", {a.name for a in cfg.agents}
    )
    installed_model(cfg.perception.asr_model)
    perception = Perception(cfg)  # builds whisper-tiny-en with the robots' names as hotwords
    components = session_mod.load_components(cfg)
    transcript = tmp_path / "transcript.jsonl"
    session = session_mod.build_session(cfg, components, perception=perception, transcript_path=transcript)

    heard: list[tuple[str, str]] = []
    for scripted in scenario.sessions:
        for turn in scripted.turns:
            frames = {a: np.asarray(image.open(p).convert("RGB")) for a, p in turn.images.items()}
            result = session.turn(turn.say, user_id=scripted.user_id, audio=turn.audio, frames=frames)
            assert turn.audio is not None
            heard.append((speech_index[turn.audio.name]["text"], result.text))
            for agent, obs in result.observations.items():
                assert obs.source == "asr" and obs.text == result.text
                faced = turn.images[agent].name == "twin_user_facing.png"
                assert obs.cues.user_facing is faced, (agent, obs.cues)
            if turn.expect is not None:
                assert set(result.decision.selected) == set(turn.expect), (result.text, result.decision)
            # the user said their name in the first turn; later turns are attributed to them
            assert {o.user_id for o in result.observations.values()} == {"alex"}
    print("\n".join(f"{ref!r} -> {hyp!r}" for ref, hyp in heard))
    assert word_error_rate(heard) <= 0.2, heard
    records = transcript.read_text(encoding="utf-8")
    assert records.count('"type": "observation"') + records.count('"type":"observation"') == 6
