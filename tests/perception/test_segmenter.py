"""End-of-utterance detection and barge-in on arrays (no microphone needed)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from m2hri_edge.evaluation.perception import room_echo
from m2hri_edge.perception.audio import SAMPLE_RATE, read_wav
from m2hri_edge.perception.microphone import utterances, watch_barge_in
from m2hri_edge.perception.segmenter import BargeInDetector, UtteranceSegmenter

SPEECH = Path(__file__).resolve().parents[1] / "fixtures" / "speech"
RNG = np.random.default_rng(11)


def _hiss(seconds: float, level: float = 0.002) -> np.ndarray:
    return (RNG.standard_normal(int(seconds * SAMPLE_RATE)) * level).astype(np.float32)


def _chunks(signal: np.ndarray, size: int = 512):
    for i in range(0, signal.size, size):
        yield signal[i : i + size]


def _speech_bounds(speech: np.ndarray) -> tuple[float, float]:
    """First and last 10 ms windows clearly above digital silence, in seconds."""
    win = 160
    levels = np.array([np.sqrt(np.mean(speech[i : i + win] ** 2)) for i in range(0, speech.size - win, win)])
    loud = np.nonzero(levels > 0.01)[0]
    return loud[0] * win / SAMPLE_RATE, (loud[-1] + 1) * win / SAMPLE_RATE


@pytest.fixture(scope="module")
def user_speech() -> np.ndarray:
    return read_wav(SPEECH / "user_04.wav")


def test_one_sentence_in_a_quiet_room(user_speech):
    lead = 1.0
    signal = np.concatenate([_hiss(lead), user_speech + _hiss(user_speech.size / SAMPLE_RATE), _hiss(1.5)])
    found = list(utterances(_chunks(signal), UtteranceSegmenter(end_silence_ms=600)))
    assert len(found) == 1
    on, off = _speech_bounds(user_speech)
    utt = found[0]
    assert utt.start_s == pytest.approx(lead + on, abs=0.1)
    assert utt.end_s == pytest.approx(lead + off, abs=0.1)
    # the end is declared one silence window after the last voiced frame
    assert 0.58 <= utt.end_delay_s <= 0.66
    assert not utt.truncated
    # the cut keeps the whole sentence (onset pre-roll included)
    assert utt.audio.size / SAMPLE_RATE >= off - on


def test_short_pauses_do_not_split_but_long_ones_do(user_speech):
    def room(*parts: np.ndarray) -> np.ndarray:
        signal = np.concatenate(parts)
        return signal + _hiss(signal.size / SAMPLE_RATE)

    silent = np.zeros_like
    # the WAV's own trailing and leading silence make a ~0.45 s pause between the two sentences
    one = room(silent(_hiss(0.5)), user_speech, user_speech, silent(_hiss(1.0)))
    two = room(silent(_hiss(0.5)), user_speech, silent(_hiss(1.2)), user_speech, silent(_hiss(1.0)))
    assert len(list(utterances(_chunks(one), UtteranceSegmenter(end_silence_ms=600)))) == 1
    found = list(utterances(_chunks(two), UtteranceSegmenter(end_silence_ms=600)))
    assert len(found) == 2
    assert found[1].start_s > found[0].end_s + 1.0


def test_stationary_noise_and_clicks_open_no_utterance():
    noise = _hiss(4.0, level=0.05)
    assert list(utterances(_chunks(noise), UtteranceSegmenter())) == []
    clicks = _hiss(3.0)
    clicks[SAMPLE_RATE : SAMPLE_RATE + 800] += 0.5  # 50 ms bang: shorter than min_speech_ms
    assert list(utterances(_chunks(clicks), UtteranceSegmenter(min_speech_ms=250))) == []


def test_endless_speech_is_cut_at_the_maximum(user_speech):
    long = np.concatenate([_hiss(0.5)] + [user_speech] * 4)
    found = list(utterances(_chunks(long), UtteranceSegmenter(max_utterance_s=3.0)))
    assert found[0].truncated
    assert found[0].end_s - found[0].start_s <= 3.05


def test_chunk_size_does_not_change_the_result(user_speech):
    signal = np.concatenate([_hiss(0.5), user_speech, _hiss(1.0)])
    a = list(utterances(_chunks(signal, 160), UtteranceSegmenter()))
    b = list(utterances(_chunks(signal, 4096), UtteranceSegmenter()))
    assert [(u.start_s, u.end_s) for u in a] == [(u.start_s, u.end_s) for u in b]


def test_segmented_utterance_transcribes(tiny_asr, user_speech):
    signal = np.concatenate([_hiss(0.8), user_speech, _hiss(1.0)])
    (utt,) = list(utterances(_chunks(signal), UtteranceSegmenter()))
    assert tiny_asr.transcribe(utt.audio)[0].lower().startswith("please turn to the left")


# -- barge-in ---------------------------------------------------------------------------------


_room = room_echo


@pytest.fixture(scope="module")
def robot_voice() -> np.ndarray:
    return read_wav(SPEECH / "robot_01.wav")


def _run(mic: np.ndarray, ref: np.ndarray | None, **kw) -> BargeInDetector:
    det = BargeInDetector(**kw)
    det.feed(_hiss(0.5, 0.001))  # the room before the robot speaks
    fired: list[float] = []
    watch_barge_in(_chunks(mic), det, fired.append, reference=None if ref is None else _chunks(ref))
    assert (det.triggered_s is not None) == bool(fired)
    return det


def _with_user(echo: np.ndarray, user: np.ndarray, at_s: float, gain: float = 0.5) -> np.ndarray:
    mix = echo.copy()
    s = int(at_s * SAMPLE_RATE)
    part = user[: mix.size - s] * gain
    mix[s : s + part.size] += part
    return mix


@pytest.mark.parametrize("robot", ["robot_01", "robot_02"])
@pytest.mark.parametrize("gain", [0.2, 0.5, 1.0])
@pytest.mark.parametrize("delay_ms, room", [(20.0, 0), (90.0, 1), (60.0, 2)])
def test_robots_own_voice_never_triggers_barge_in(robot, gain, delay_ms, room):
    voice = read_wav(SPEECH / f"{robot}.wav")
    echo = _room(voice, delay_ms, gain, seed=room) + _hiss(voice.size / SAMPLE_RATE, 0.002)
    det = _run(echo, voice)
    assert det.triggered_s is None
    assert det.delay is not None and abs(det.delay + det.taps // 8 - delay_ms * 16) <= 16
    # nor without the reference (the robot's own level sets the bar)
    assert _run(echo, None).triggered_s is None


def test_user_speaking_over_the_robot_triggers_barge_in(robot_voice):
    user = read_wav(SPEECH / "user_02.wav")
    onset, _ = _speech_bounds(user)
    echo = _room(robot_voice) + _hiss(robot_voice.size / SAMPLE_RATE, 0.002)
    at = 1.2
    det = _run(_with_user(echo, user, at), robot_voice)
    assert det.triggered_s is not None
    # fires within half a second of the user's first word (trigger_ms is 200)
    assert at + onset + 0.15 <= det.triggered_s <= at + onset + 0.5


def test_user_as_loud_as_the_robot_is_heard_only_with_the_reference(robot_voice):
    """Without the playback signal a user at the robot's own level cannot be told apart."""
    user = read_wav(SPEECH / "user_02.wav")
    echo = _room(robot_voice) + _hiss(robot_voice.size / SAMPLE_RATE, 0.002)
    mixed = _with_user(echo, user, 1.2, gain=0.5)
    assert _run(mixed, robot_voice).triggered_s is not None
    assert _run(mixed, None).triggered_s is None


def test_without_reference_a_clearly_louder_user_triggers_and_the_robot_does_not(robot_voice):
    user = read_wav(SPEECH / "user_02.wav")
    echo = _room(robot_voice, gain=0.2) + _hiss(robot_voice.size / SAMPLE_RATE, 0.002)
    assert _run(echo, None).triggered_s is None
    assert _run(_with_user(echo, user, 1.2, gain=1.0), None).triggered_s is not None


def test_user_speech_during_warmup_is_not_mistaken_for_echo(robot_voice):
    """Speech that starts with the robot still fires once warm-up ends (it is not learned as echo)."""
    user = read_wav(SPEECH / "user_07.wav")
    echo = _room(robot_voice) + _hiss(robot_voice.size / SAMPLE_RATE, 0.002)
    det = _run(_with_user(echo, np.concatenate([user, user]), 0.1), robot_voice)
    assert det.triggered_s is not None


def test_reference_must_match_the_microphone_chunks(robot_voice):
    det = BargeInDetector()
    det.robot_started()
    with pytest.raises(ValueError, match="same length"):
        det.feed(robot_voice[:640], robot_voice[:320])
