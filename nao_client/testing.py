"""Test helpers that ship with nao_client: stand-in NAOqi services on a loopback service directory.

:class:`FakeNaoqi` hosts a real libqi service directory (``qi.Session().listenStandalone``) with
stand-ins named ALTextToSpeech, ALAnimatedSpeech, ALMotion, ALRobotPosture, ALVideoDevice and
ALMemory that record every call. :class:`nao_client.adapters.qi_adapter.QiAdapter` connects to it
exactly as it would to a NAO, over the real NAOqi protocol, so the adapter is tested without a
robot. Motions take ``motion_s`` seconds and stop early on stopMove/killAll, as on a NAO.
"""

from __future__ import annotations

import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any


def wait_for(predicate: Callable[[], bool], timeout_s: float = 5.0, step_s: float = 0.01) -> bool:
    """Polls ``predicate`` until it holds or ``timeout_s`` passes; never blocks longer."""
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        if predicate():
            return True
        time.sleep(step_s)
    return bool(predicate())


def child_env() -> dict[str, str]:
    """This environment, with the checkout holding nao_client importable (for subprocesses)."""
    import os
    from pathlib import Path

    env = dict(os.environ)
    root = str(Path(__file__).resolve().parents[1])
    env["PYTHONPATH"] = os.pathsep.join(p for p in (root, env.get("PYTHONPATH", "")) if p)
    return env


def free_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class _Recorder:
    def __init__(self, log: list[tuple[Any, ...]], lock: threading.Lock) -> None:
        self._log = log
        self._lock = lock

    def _rec(self, *call: Any) -> None:
        with self._lock:
            self._log.append((time.monotonic(), *call))


def _services(fake: FakeNaoqi) -> dict[str, Any]:
    import qi

    class TextToSpeech(_Recorder):
        def say(self, text: str) -> None:
            self._rec("ALTextToSpeech.say", text)
            fake.interrupt.clear()
            fake.interrupt.wait(fake.speech_s)

        def stopAll(self) -> None:  # noqa: N802 - NAOqi's name
            self._rec("ALTextToSpeech.stopAll")
            fake.interrupt.set()

    class AnimatedSpeech(_Recorder):
        def say(self, text: str) -> None:
            self._rec("ALAnimatedSpeech.say", text)

    @qi.multiThreaded()
    class Motion(_Recorder):
        def angleInterpolation(self, names: Any, angles: Any, times: Any, absolute: bool) -> None:  # noqa: N802
            self._rec(
                "ALMotion.angleInterpolation", list(names), _plain(angles), _plain(times), bool(absolute)
            )
            fake.interrupt.clear()
            fake.interrupt.wait(fake.motion_s)

        def moveTo(self, x: float, y: float, theta: float) -> bool:  # noqa: N802
            self._rec("ALMotion.moveTo", float(x), float(y), float(theta))
            fake.interrupt.clear()
            return not fake.interrupt.wait(fake.motion_s)

        def stopMove(self) -> None:  # noqa: N802
            self._rec("ALMotion.stopMove")
            fake.interrupt.set()

        def killAll(self) -> None:  # noqa: N802
            self._rec("ALMotion.killAll")
            fake.interrupt.set()

        def getAngles(self, names: Any, use_sensors: bool) -> list[float]:  # noqa: N802
            return [0.0 for _ in names]

    class RobotPosture(_Recorder):
        def goToPosture(self, name: str, speed: float) -> bool:  # noqa: N802
            self._rec("ALRobotPosture.goToPosture", str(name), float(speed))
            return True

    # NAOqi returns the image as an ALValue array whose 7th element is a binary buffer
    image_sig = qi.List(qi.Dynamic)
    image_sig.signature = "(iiiiiiri)"

    class VideoDevice(_Recorder):
        def subscribeCamera(self, name: str, index: int, resolution: int, colorspace: int, fps: int) -> str:  # noqa: N802
            self._rec(
                "ALVideoDevice.subscribeCamera", str(name), int(index), int(resolution), int(colorspace)
            )
            return f"{name}_handle"

        @qi.bind(image_sig, (qi.String,))
        def getImageRemote(self, handle: str) -> tuple[Any, ...]:  # noqa: N802
            self._rec("ALVideoDevice.getImageRemote", str(handle))
            w, h = fake.image_size
            return (w, h, 3, 11, 0, 0, bytes([fake.image_value, 0, 255]) * (w * h), 0)

        def unsubscribe(self, handle: str) -> bool:
            self._rec("ALVideoDevice.unsubscribe", str(handle))
            return True

    class Memory(_Recorder):
        def getData(self, key: str) -> float:  # noqa: N802
            return float(fake.memory.get(str(key), 0.0))

    return {
        "ALTextToSpeech": TextToSpeech(fake.calls, fake.lock),
        "ALAnimatedSpeech": AnimatedSpeech(fake.calls, fake.lock),
        "ALMotion": Motion(fake.calls, fake.lock),
        "ALRobotPosture": RobotPosture(fake.calls, fake.lock),
        "ALVideoDevice": VideoDevice(fake.calls, fake.lock),
        "ALMemory": Memory(fake.calls, fake.lock),
    }


def _plain(value: Any) -> Any:
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    return float(value)


class FakeNaoqi:
    """A NAOqi service directory on ``tcp://127.0.0.1:PORT`` with recording stand-in services.

    Attributes:
        url: where to connect (pass it as the agent's ``address``).
        calls: (monotonic time, "Service.method", args...) tuples, in call order.
        memory: ALMemory values (set keys to raise events).
        motion_s / speech_s: how long moves and speech last unless stopped.
    """

    def __init__(
        self, motion_s: float = 0.0, speech_s: float = 0.0, services: tuple[str, ...] | None = None
    ) -> None:
        import qi

        self.motion_s = motion_s
        self.speech_s = speech_s
        self.image_size = (16, 12)
        self.image_value = 128
        self.memory: dict[str, float] = {"Device/SubDeviceList/Battery/Charge/Sensor/Value": 0.9}
        self.calls: list[tuple[Any, ...]] = []
        self.lock = threading.Lock()
        self.interrupt = threading.Event()
        self.url = f"tcp://127.0.0.1:{free_port()}"
        self._session = qi.Session()
        self._session.listenStandalone(self.url)
        for name, obj in _services(self).items():
            if services is None or name in services:
                self._session.registerService(name, obj)

    def names(self) -> list[str]:
        """The "Service.method" of every call so far."""
        with self.lock:
            return [c[1] for c in self.calls]

    def calls_to(self, name: str) -> list[tuple[Any, ...]]:
        with self.lock:
            return [c for c in self.calls if c[1] == name]

    def close(self) -> None:
        self._session.close()

    def __enter__(self) -> FakeNaoqi:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def run_nao_client(
    keys_dir: str | Path, work: Path, timeout_s: float = 60
) -> subprocess.CompletedProcess[str]:
    """Runs ``python -m nao_client`` for one robot on the recording adapter with ``keys_dir``.

    Returns when it exits.
    """
    config = work / "lab.toml"
    config.write_text(
        "[[agents]]\nname = 'A'\nrobot_id = 'nao_a'\n"
        "personality = {openness = 3, conscientiousness = 3, extraversion = 3, agreeableness = 3, "
        "neuroticism = 3}\n"
        f"[bridge]\nendpoint = 'tcp://127.0.0.1:0'\nkeys_dir = '{keys_dir}'\n"
        f"state_dir = '{work / 'state'}'\nadapter = 'recording'\n"
    )
    return subprocess.run(
        [sys.executable, "-m", "nao_client", "--config", str(config)],
        capture_output=True,
        text=True,
        timeout=timeout_s,
        env=child_env(),
    )
