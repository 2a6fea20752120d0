"""`m2hri transcribe` and `m2hri cues` through the real command line entry point."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from m2hri_edge.cli import main
from m2hri_edge.perception.audio import SAMPLE_RATE, write_wav

REPO = Path(__file__).resolve().parents[2]


@pytest.mark.model
def test_transcribe_prints_what_was_said_and_nothing_for_silence(
    tmp_path, capsys, user_lines, installed_model
):
    installed_model("whisper-tiny-en")
    silence = tmp_path / "silence.wav"
    write_wav(silence, np.zeros(2 * SAMPLE_RATE, np.float32))
    wav, ref = user_lines[3]
    assert main(["transcribe", "--model", "whisper-tiny-en", str(wav), str(silence)]) == 0
    out, err = capsys.readouterr()
    lines = out.splitlines()
    assert lines[0] == ref and lines[1] == ""
    assert "RTF" in err and "silence.wav" in err


@pytest.mark.model
def test_transcribe_json(capsys, user_lines, installed_model):
    installed_model("whisper-tiny-en")
    wav, ref = user_lines[1]
    assert main(["transcribe", "--json", "--model", "whisper-tiny-en", str(wav)]) == 0
    record = json.loads(capsys.readouterr().out)
    assert record["text"] == ref and record["segments"][0]["rejected"] == "" and record["rtf"] > 0


@pytest.mark.model
def test_transcribe_with_the_configs_robot_names(capsys, installed_model):
    installed_model("whisper-tiny-en")
    wav = REPO / "tests" / "fixtures" / "speech" / "turn_02.wav"
    assert main(["transcribe", "--config", str(REPO / "configs" / "twin-ci.toml"), str(wav)]) == 0
    assert capsys.readouterr().out.splitlines()[0] == "Nova, can you wave at me?"
    args = ["transcribe", "--model", "whisper-tiny-en", "--hotword", "Nova", "--hotword", "Orion", str(wav)]
    assert main(args) == 0
    assert capsys.readouterr().out.startswith("Nova")


def test_transcribe_errors_are_one_line_and_exit_2(tmp_path, capsys):
    assert main(["transcribe", "--model", str(tmp_path), "x.wav"]) == 2
    assert "no model.bin" in capsys.readouterr().err
    bad = tmp_path / "bad.toml"
    bad.write_text('[perception]\nasr_beam_size = 0\n[[agents]]\nname="A"\nrobot_id="a"\n')
    assert main(["transcribe", "--config", str(bad), "x.wav"]) == 2
    assert "bad.toml" in capsys.readouterr().err


def test_cues_command(capsys):
    pytest.importorskip("cv2")
    pytest.importorskip("PIL")
    img = REPO / "tests" / "fixtures" / "images" / "twin_user_facing.png"
    assert main(["cues", str(img)]) == 0
    assert "the user is looking at you" in capsys.readouterr().out
    assert main(["cues", "--json", str(img)]) == 0
    assert json.loads(capsys.readouterr().out)["cues"]["faces"] == 1
    assert main(["cues", str(img.with_name("missing.png"))]) == 2


def test_importing_perception_loads_no_heavy_library():
    code = (
        "import sys, m2hri_edge.perception, m2hri_edge.perception.cli, m2hri_edge.perception.vlm, "
        "m2hri_edge.perception.asr, m2hri_edge.perception.camera, m2hri_edge.perception.microphone\n"
        "heavy = [m for m in ('cv2', 'torch', 'transformers', "
        "'faster_whisper', 'ctranslate2', 'sounddevice') "
        "if m in sys.modules]\n"
        "print(','.join(heavy))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=REPO)
    assert out.stdout.strip() == ""
