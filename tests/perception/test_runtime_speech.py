"""Speech made at run time with espeak-ng (skipped without it), and audio formats other than WAV."""

from __future__ import annotations

import importlib.util
import subprocess
from pathlib import Path

import pytest

from m2hri_edge.evaluation.wer import word_error_rate
from m2hri_edge.perception.asr import Transcriber

pytestmark = pytest.mark.model
FIXTURES = Path(__file__).resolve().parents[1] / "fixtures"


def _make_speech():
    spec = importlib.util.spec_from_file_location("make_speech", FIXTURES / "make_speech.py")
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    if not module.have_tools():
        pytest.skip("espeak-ng and sox are not installed: apt-get install espeak-ng sox")
    return module


@pytest.mark.parametrize(
    "text",
    [
        "Orion, please look at me.",
        "Nova, what did we talk about last time?",
        "Could you both sit down, please?",
    ],
)
def test_new_sentences_synthesized_now(tmp_path, tiny_asr, text):
    make = _make_speech()
    wav = tmp_path / "said.wav"
    make.synthesize(text, wav)
    asr = Transcriber(tiny_asr.model_path, hotwords=["Nova", "Orion"])
    heard = asr.transcribe(wav)[0]
    assert word_error_rate([(text, heard)]) <= 0.25, heard


def test_flac_is_decoded_like_wav(tmp_path, tiny_asr):
    _make_speech()
    wav = FIXTURES / "speech" / "user_04.wav"
    flac = tmp_path / "user_04.flac"
    subprocess.run(["sox", str(wav), str(flac)], check=True)
    assert tiny_asr.transcribe(flac)[0] == tiny_asr.transcribe(wav)[0]
