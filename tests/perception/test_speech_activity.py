"""The executors tell the microphone when a robot talks: barge-in through the real twin and the real bridge.

A speak action runs on the twin executor (realtime) or through the bridge to a spawned nao_client on
loopback (twin adapter, real time scale). Meanwhile microphone audio goes through ``SpeechInput``: the
robot's own voice must neither become a user utterance nor trigger barge-in, the user talking over it
must stop the robot early, and after the robot stopped the user's words are utterances again.
"""

from __future__ import annotations

import threading
import time
from pathlib import Path

import numpy as np
import pytest

from m2hri_edge.config import config_from_dict
from m2hri_edge.execution.activity import speaking
from m2hri_edge.execution.twin import TwinExecutor, TwinGate
from m2hri_edge.perception.audio import SAMPLE_RATE, read_wav
from m2hri_edge.perception.microphone import SpeechInput
from m2hri_edge.perception.segmenter import BargeInDetector, UtteranceSegmenter
from m2hri_edge.types import Action, ExecutionResult

SPEECH = Path(__file__).resolve().parents[1] / "fixtures" / "speech"
CHUNK = 320
LONG_LINE = (
    "Let me tell you a long story about the little robots who lived in a lab, learned to dance, "
    "and greeted every visitor who came through the door with a song."
)


class Relay:
    """Forwards to a SpeechInput and records the calls, so the test knows when speech began."""

    def __init__(self, inner: SpeechInput) -> None:
        self.inner = inner
        self.calls: list[tuple[str, str]] = []
        self.started = threading.Event()

    def robot_started(self, agent: str) -> None:
        self.calls.append(("started", agent))
        self.inner.robot_started(agent)
        self.started.set()

    def robot_stopped(self, agent: str) -> None:
        self.calls.append(("stopped", agent))
        self.inner.robot_stopped(agent)


def _hiss(n: int, rng: np.random.Generator) -> np.ndarray:
    return (rng.standard_normal(n) * 0.002).astype(np.float32)


def _feed(inp: SpeechInput, signal: np.ndarray) -> None:
    for i in range(0, signal.size - CHUNK + 1, CHUNK):
        inp.process(signal[i : i + CHUNK])


def test_speaking_brackets_speak_actions_only_and_always_closes():
    relay = Relay(SpeechInput(None, UtteranceSegmenter(), BargeInDetector()))
    with speaking(relay, "Nova", "gesture"):
        pass
    with speaking(None, "Nova", "speak"):
        pass
    assert relay.calls == []
    with pytest.raises(RuntimeError), speaking(relay, "Nova", "speak"):
        raise RuntimeError("the robot failed")
    assert relay.calls == [("started", "Nova"), ("stopped", "Nova")]


def _talk_over_the_robot(
    run_speak, stop_robot
) -> tuple[Relay, SpeechInput, list[str], float, ExecutionResult]:
    """Starts ``run_speak()`` in a thread, plays the robot's echo then the user over it into SpeechInput.

    Returns the relay, the input, who was interrupted, how long the speak action took and its result.
    """
    rng = np.random.default_rng(3)
    robot, user = read_wav(SPEECH / "robot_01.wav"), read_wav(SPEECH / "user_02.wav")
    fired: list[str] = []

    def barge_in(agent: str) -> None:
        fired.append(agent)
        stop_robot()

    inp = SpeechInput(None, UtteranceSegmenter(), BargeInDetector(), on_barge_in=barge_in)
    relay = Relay(inp)
    out: dict[str, object] = {}

    def speak() -> None:
        t0 = time.perf_counter()
        out["result"] = run_speak(relay)
        out["elapsed"] = time.perf_counter() - t0

    worker = threading.Thread(target=speak, daemon=True)
    worker.start()
    assert relay.started.wait(30.0), "the executor never said the robot started speaking"
    # the robot's own voice, as the microphone hears it: no utterance, no barge-in
    echo = robot * 0.3
    _feed(inp, echo + _hiss(echo.size, rng))
    assert fired == [] and inp.next_utterance(timeout_s=0) is None
    # the user talks over the robot (which is still talking), clearly louder than its echo
    still = np.resize(echo, user.size)
    _feed(inp, user + still + _hiss(user.size, rng))
    worker.join(30.0)
    assert not worker.is_alive(), "the robot was not stopped"
    return relay, inp, fired, float(out["elapsed"]), out["result"]  # type: ignore[return-value]


CFG = config_from_dict(
    {
        "twin": {"room_m": [4.0, 4.0], "user_pose": [1.2, 0.0, 3.14159]},
        "agents": [
            {"name": "Nova", "robot_id": "nao_a", "pose": [0.0, 0.5, 0.0], "personality": dict.fromkeys(
                ("openness", "conscientiousness", "extraversion", "agreeableness", "neuroticism"), 3)},
            {"name": "Orion", "robot_id": "nao_b", "pose": [0.0, -0.5, 0.0], "personality": dict.fromkeys(
                ("openness", "conscientiousness", "extraversion", "agreeableness", "neuroticism"), 3)},
        ],
    }
)


def test_twin_executor_speech_goes_to_barge_in_and_the_user_stops_it():
    with TwinGate(CFG, approval_key=b"k" * 32) as gate:
        executor = TwinExecutor(gate, realtime=True)
        action = Action("speak", {"text": LONG_LINE})
        ((verdict, _),) = gate.review("Nova", [action])
        assert verdict.accepted and verdict.duration_s > 6.0

        def run(relay: Relay) -> ExecutionResult:
            executor.speech_activity = relay
            return executor.execute("Nova", action)

        relay, inp, fired, elapsed, result = _talk_over_the_robot(run, executor.stop)
        assert result.ok
        assert fired == ["Nova"] and inp.pop_interrupted() == ("Nova",)
        assert executor.stops == 1 and elapsed < verdict.duration_s - 2.0
        assert relay.calls == [("started", "Nova"), ("stopped", "Nova")]
        # the interrupting words were kept, and once the robot stopped the microphone is the user's again
        _feed(inp, _hiss(SAMPLE_RATE, np.random.default_rng(4)))
        assert inp.next_utterance(timeout_s=0) is not None
        # a gesture is not speech: the listener hears nothing of it
        executor.execute("Nova", Action("gesture", {"name": "wave"}))
        assert relay.calls == [("started", "Nova"), ("stopped", "Nova")]


@pytest.mark.slow
def test_bridge_executor_speech_goes_to_barge_in_and_the_user_stops_it(tmp_path):
    from m2hri_edge.bridge.executor import BridgeExecutor
    from m2hri_edge.bridge.local import spawn_local_client
    from m2hri_edge.bridge.testing import lab_config
    from m2hri_wire.keys import load_approval_key

    cfg = lab_config(tmp_path, adapter="twin", twin_time_scale=1.0)
    handle = spawn_local_client(cfg, adapter="twin", ready_timeout_s=60)
    gate = TwinGate(handle.cfg, approval_key=load_approval_key(cfg.bridge.keys_dir))
    executor = BridgeExecutor(handle.cfg, mirror=gate.mirror)
    try:
        assert executor.wait_connected(10.0)
        action = Action("speak", {"text": LONG_LINE})
        ((verdict, approval),) = gate.review("nao_a", [action])
        assert verdict.accepted and verdict.duration_s > 6.0

        def run(relay: Relay) -> ExecutionResult:
            executor.speech_activity = relay
            return executor.execute_approved("Agent0", action, approval)

        relay, inp, fired, elapsed, result = _talk_over_the_robot(run, executor.stop)
        # nao_client stopped the twin's speech part-way and says so
        assert not result.ok and "stopped" in result.detail, result.detail
        assert fired == ["Agent0"] and inp.pop_interrupted() == ("Agent0",)
        assert elapsed < verdict.duration_s - 2.0
        assert relay.calls == [("started", "Agent0"), ("stopped", "Agent0")]
    finally:
        executor.close()
        gate.close()
        handle.stop()
