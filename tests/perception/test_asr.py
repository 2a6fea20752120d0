"""Speech recognition on real models: accuracy on espeak-ng sentences, silence and noise give nothing."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from m2hri_edge.evaluation.wer import word_error_rate
from m2hri_edge.perception.asr import ASRError, Transcriber, resolve_model
from m2hri_edge.perception.audio import SAMPLE_RATE, AudioError, read_wav

pytestmark = pytest.mark.model


def _wer(asr: Transcriber, lines) -> tuple[float, list[tuple[str, str]]]:
    pairs = [(ref, asr.transcribe(path)[0]) for path, ref in lines]
    return word_error_rate(pairs), pairs


def _report(label: str, wer: float, pairs: list[tuple[str, str]]) -> None:
    print(f"\n{label}: WER {wer:.3f} over {len(pairs)} sentences")
    for ref, hyp in pairs:
        print(f"  {ref!r} -> {hyp!r}")


def test_base_wer_on_robot_directed_sentences(base_asr, directed_lines):
    # as Perception runs it: the robots' names as hotwords
    asr = Transcriber(base_asr.model_path, hotwords=["Nova", "Orion"])
    wer, pairs = _wer(asr, directed_lines)
    _report("whisper-base", wer, pairs)
    assert wer <= 0.15, pairs


def test_tiny_en_wer_is_reported_and_sane(tiny_asr, directed_lines):
    asr = Transcriber(tiny_asr.model_path, hotwords=["Nova", "Orion"])
    wer, pairs = _wer(asr, directed_lines)
    _report("whisper-tiny-en", wer, pairs)
    # tiny.en is the CI model: weaker than base but it must still get most words right
    assert wer <= 0.25, pairs


@pytest.mark.parametrize(
    "name, make",
    [
        ("digital silence", lambda rng: np.zeros(3 * SAMPLE_RATE, np.float32)),
        ("room hiss", lambda rng: (rng.standard_normal(3 * SAMPLE_RATE) * 0.003).astype(np.float32)),
        ("white noise", lambda rng: (rng.standard_normal(3 * SAMPLE_RATE) * 0.1).astype(np.float32)),
        (
            "loud white noise",
            lambda rng: np.clip(rng.standard_normal(3 * SAMPLE_RATE) * 0.5, -1, 1).astype(np.float32),
        ),
        (
            "hum",
            lambda rng: (0.2 * np.sin(2 * np.pi * 100 * np.arange(3 * SAMPLE_RATE) / SAMPLE_RATE)).astype(
                np.float32
            ),
        ),
    ],
)
def test_silence_and_noise_give_no_text(tiny_asr, name, make):
    text, info = tiny_asr.transcribe(make(np.random.default_rng(7)))
    assert text == "", f"{name} was transcribed as {text!r}: {info.segments}"


def test_robot_names_as_hotwords(tiny_asr, speech_index):
    """espeak-ng's "Nova" is "No, but" to plain tiny.en; with the robots' names as hotwords it is Nova."""
    from pathlib import Path

    wav = Path(__file__).resolve().parents[1] / "fixtures" / "speech" / "turn_02.wav"
    assert not tiny_asr.transcribe(wav)[0].startswith("Nova")
    biased = Transcriber(tiny_asr.model_path, hotwords=["Nova", "Orion"])
    assert biased.transcribe(wav)[0] == speech_index["turn_02.wav"]["text"]
    # the bias must not make noise or silence speak
    noise = (np.random.default_rng(5).standard_normal(3 * SAMPLE_RATE) * 0.1).astype(np.float32)
    assert biased.transcribe(noise)[0] == ""
    assert biased.transcribe(np.zeros(2 * SAMPLE_RATE, np.float32))[0] == ""


def test_noise_gives_no_text_without_vad_either(tiny_asr):
    """The segment guards alone (VAD off) still keep noise out."""
    asr = Transcriber(tiny_asr.model_path, vad=False)
    noise = (np.random.default_rng(3).standard_normal(3 * SAMPLE_RATE) * 0.1).astype(np.float32)
    assert asr.transcribe(noise)[0] == ""


def test_speech_padded_with_noise_is_still_heard(tiny_asr, user_lines):
    path, ref = user_lines[1]
    speech = read_wav(path)
    rng = np.random.default_rng(1)
    pad = (rng.standard_normal(SAMPLE_RATE) * 0.01).astype(np.float32)
    noisy = np.concatenate([pad, speech + (rng.standard_normal(speech.size) * 0.01).astype(np.float32), pad])
    text, info = tiny_asr.transcribe(noisy)
    assert word_error_rate([(ref, text)]) <= 0.2, text
    assert info.duration_s == pytest.approx(noisy.size / SAMPLE_RATE)
    assert info.speech_s < info.duration_s  # the VAD cut the padding


def test_int16_arrays_and_paths_agree(tiny_asr, user_lines):
    path, _ = user_lines[0]
    # the exact inverse of read_wav's scaling, so both calls see the same samples
    pcm = np.round(read_wav(path) * 32768).astype(np.int16)
    assert tiny_asr.transcribe(pcm)[0] == tiny_asr.transcribe(path)[0]


def test_segment_guards_reject_untrustworthy_segments(tiny_asr):
    def seg(**kw):
        base = {"text": " hello there", "no_speech_prob": 0.1, "avg_logprob": -0.3, "compression_ratio": 1.2}
        return SimpleNamespace(**{**base, **kw})

    assert tiny_asr._verdict(seg()) == ""
    assert "no_speech_prob" in tiny_asr._verdict(seg(no_speech_prob=0.9))
    assert "avg_logprob" in tiny_asr._verdict(seg(avg_logprob=-1.6))
    assert "compression_ratio" in tiny_asr._verdict(seg(compression_ratio=3.1))
    assert tiny_asr._verdict(seg(text=" ...")) == "no words"


def test_bad_inputs_name_the_problem(tiny_asr, tmp_path):
    with pytest.raises(AudioError, match="no such audio file"):
        tiny_asr.transcribe(tmp_path / "missing.wav")
    junk = tmp_path / "junk.wav"
    junk.write_bytes(b"this is not audio at all" * 10)
    with pytest.raises(AudioError, match="junk.wav"):
        tiny_asr.transcribe(junk)
    with pytest.raises(AudioError, match="1-D"):
        tiny_asr.transcribe(np.zeros((2, 3, 4), np.float32))
    with pytest.raises(ASRError, match="no model.bin"):
        Transcriber(tmp_path)
    with pytest.raises(ASRError, match="whisper-nonexistent"):
        resolve_model("whisper-nonexistent")


def test_short_commands_use_a_short_window_and_keep_the_words(base_asr, directed_lines):
    """After the VAD a 2-3 s command is encoded in 12 s, not 30 s, with base's words unchanged or better."""
    from m2hri_edge.perception.asr import _repeats_itself

    short = Transcriber(base_asr.model_path, hotwords=["Nova", "Orion"])
    full = Transcriber(base_asr.model_path, hotwords=["Nova", "Orion"], window_margin_s=0)
    lines = directed_lines[:4]
    results = [short.transcribe(path) for path, _ in lines]
    assert [info.window_s for _, info in results] == [12.0] * len(lines)
    short_wer = word_error_rate([(ref, text) for (_, ref), (text, _) in zip(lines, results, strict=True)])
    full_wer, _ = _wer(full, lines)
    assert short_wer <= full_wer + 0.05
    assert all(info.window_s == 30.0 for _, info in (full.transcribe(lines[0][0]),))
    # windows grow with the speech and give way to Whisper's own 30 s beyond it
    assert short._window_s(2.0) == 12.0 and short._window_s(8.4) == pytest.approx(14.4)
    assert short._window_s(25.0) is None
    assert _repeats_itself("Both on you, please stand up. Both on you, please stand up.")
    assert not _repeats_itself("Hello robot, my name is Alex.")


def test_an_unsure_short_decode_is_redone_in_the_full_window(tiny_asr):
    """tiny.en in a short window hears espeak-ng's 'Nova' as 'of a...' with low confidence: 30 s it is."""
    from pathlib import Path

    wav = Path(__file__).resolve().parents[1] / "fixtures" / "speech" / "turn_02.wav"
    biased = Transcriber(tiny_asr.model_path, hotwords=["Nova", "Orion"])
    text, info = biased.transcribe(wav)
    assert text.startswith("Nova") and info.window_s == 30.0
    never = Transcriber(tiny_asr.model_path, hotwords=["Nova", "Orion"], window_logprob_min=-5.0)
    assert never.transcribe(wav)[1].window_s == 12.0
