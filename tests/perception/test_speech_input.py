"""SpeechInput: one microphone stream routed to utterances or barge-in, on arrays."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from m2hri_edge.evaluation.wer import word_error_rate
from m2hri_edge.perception.audio import SAMPLE_RATE, read_wav
from m2hri_edge.perception.microphone import SpeechInput
from m2hri_edge.perception.segmenter import BargeInDetector, UtteranceSegmenter

SPEECH = Path(__file__).resolve().parents[1] / "fixtures" / "speech"
CHUNK = 320


def _hiss(seconds: float, rng: np.random.Generator) -> np.ndarray:
    return (rng.standard_normal(int(seconds * SAMPLE_RATE)) * 0.002).astype(np.float32)


def _feed(inp: SpeechInput, signal: np.ndarray) -> None:
    for i in range(0, signal.size - CHUNK + 1, CHUNK):
        inp.process(signal[i : i + CHUNK])


@pytest.fixture()
def voices():
    return read_wav(SPEECH / "robot_01.wav"), read_wav(SPEECH / "user_02.wav")


def test_robot_voice_is_neither_an_utterance_nor_a_barge_in(voices):
    rng = np.random.default_rng(0)
    robot, user = voices
    fired: list[str] = []
    inp = SpeechInput(None, UtteranceSegmenter(), BargeInDetector(), on_barge_in=fired.append)
    _feed(inp, _hiss(0.5, rng))
    inp.robot_started("Nova")
    _feed(inp, robot * 0.3 + _hiss(robot.size / SAMPLE_RATE, rng))
    inp.robot_stopped("Nova")
    _feed(inp, _hiss(1.0, rng))
    assert fired == [] and inp.pop_interrupted() == ()
    assert inp.next_utterance(timeout_s=0) is None
    # after the robot, the user's turn is heard as usual
    _feed(inp, np.concatenate([user + _hiss(user.size / SAMPLE_RATE, rng), _hiss(1.0, rng)]))
    utt = inp.next_utterance(timeout_s=0)
    assert utt is not None and utt.end_s - utt.start_s > 1.0


def test_barge_in_stops_the_robot_and_keeps_the_users_words(voices, tiny_asr):
    rng = np.random.default_rng(1)
    robot, user = voices
    fired: list[str] = []
    inp = SpeechInput(None, UtteranceSegmenter(), BargeInDetector(), on_barge_in=fired.append)
    _feed(inp, _hiss(0.5, rng))
    inp.robot_started("Orion")
    # the robot talks for 1 s, then the user talks over it (clearly louder than the robot's echo)
    robot_part = robot[:SAMPLE_RATE] * 0.2
    overlap = robot[SAMPLE_RATE : SAMPLE_RATE + user.size] * 0.2
    overlap = np.pad(overlap, (0, user.size - overlap.size)) + user
    _feed(
        inp, np.concatenate([robot_part, overlap]) + _hiss((robot_part.size + user.size) / SAMPLE_RATE, rng)
    )
    assert fired == ["Orion"]
    inp.robot_stopped("Orion")  # the session stopped the robot
    _feed(inp, _hiss(1.0, rng))
    assert inp.pop_interrupted() == ("Orion",) and inp.pop_interrupted() == ()
    utt = inp.next_utterance(timeout_s=0)
    assert utt is not None
    text = tiny_asr.transcribe(utt.audio)[0]
    assert word_error_rate([("Can you wave your hand at me?", text)]) <= 0.3, text


def test_barge_in_can_be_switched_off(voices):
    rng = np.random.default_rng(3)
    robot, user = voices
    fired: list[str] = []
    inp = SpeechInput(None, UtteranceSegmenter(), BargeInDetector(), on_barge_in=fired.append, barge_in=False)
    _feed(inp, _hiss(0.5, rng))
    inp.robot_started("Nova")
    _feed(inp, np.pad(user, (SAMPLE_RATE, 0)) + _hiss(1.0 + user.size / SAMPLE_RATE, rng))
    inp.robot_stopped("Nova")
    _feed(inp, _hiss(1.0, rng))
    assert fired == [] and inp.pop_interrupted() == () and inp.next_utterance(timeout_s=0) is None


def test_thread_mode_reads_the_source(voices):
    rng = np.random.default_rng(2)
    _, user = voices
    signal = np.concatenate([_hiss(0.5, rng), user + _hiss(user.size / SAMPLE_RATE, rng), _hiss(1.0, rng)])
    chunks = [signal[i : i + CHUNK] for i in range(0, signal.size, CHUNK)]
    inp = SpeechInput(chunks, UtteranceSegmenter(), BargeInDetector()).start()
    assert inp.next_utterance(timeout_s=5) is not None
    assert inp.next_utterance(timeout_s=5) is None  # the source ended
    inp.stop()
    assert inp.error is None
    with pytest.raises(ValueError, match="needs a source"):
        SpeechInput(None, UtteranceSegmenter(), BargeInDetector()).start()


def test_open_speech_input_without_a_microphone_is_a_clear_error():
    from m2hri_edge.config import PerceptionConfig
    from m2hri_edge.perception.microphone import MicrophoneError, open_speech_input

    inp = None
    try:
        inp = open_speech_input(PerceptionConfig(mic_device="no-such-device"))
        # the stream opens in the reading thread: its failure surfaces as .error
        assert inp.next_utterance(timeout_s=2) is None
        assert isinstance(inp.error, MicrophoneError)
    except MicrophoneError:
        pass  # sounddevice or PortAudio missing: refused at once
    finally:
        if inp is not None:
            inp.stop()
