"""Live microphone input: chunks from ``sounddevice``, cut into utterances, watched for barge-in.

The audio source is any iterable of float32 chunks, so everything here runs on arrays in tests and
on a real microphone through :class:`Microphone`. ``sounddevice`` (and its PortAudio library, Debian
package ``libportaudio2``) is imported only when a microphone is opened.
"""

from __future__ import annotations

import queue
import threading
import time
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from typing import TYPE_CHECKING

import numpy as np

from m2hri_edge.perception.audio import SAMPLE_RATE
from m2hri_edge.perception.segmenter import BargeInDetector, Utterance, UtteranceSegmenter

if TYPE_CHECKING:
    from m2hri_edge.config import PerceptionConfig


class MicrophoneError(RuntimeError):
    """No usable microphone (library missing, no device, device busy)."""


class Microphone:
    """A mono 16 kHz input stream yielding ``chunk_ms`` float32 chunks.

    Args:
        device: a sounddevice device name or index ("" or None: the system default).
        chunk_ms: chunk length.
        max_queue: chunks buffered before the oldest are dropped (a stalled consumer must not grow
            memory without bound).
    """

    def __init__(self, device: str | int | None = None, *, chunk_ms: int = 20, max_queue: int = 500) -> None:
        try:
            import sounddevice
        except (ImportError, OSError) as exc:
            raise MicrophoneError(
                f"microphone input needs sounddevice and PortAudio (apt-get install libportaudio2): {exc}"
            ) from None
        self._sd = sounddevice
        self.device = device if device not in ("", None) else None
        self.block = SAMPLE_RATE * chunk_ms // 1000
        self._q: queue.Queue[np.ndarray] = queue.Queue(maxsize=max_queue)
        self.dropped = 0

    def _callback(self, indata: np.ndarray, frames: int, t: object, status: object) -> None:
        chunk = indata[:, 0].astype(np.float32, copy=True)
        try:
            self._q.put_nowait(chunk)
        except queue.Full:
            self.dropped += 1

    def chunks(self, stop: threading.Event | None = None) -> Iterator[np.ndarray]:
        """Yields chunks until ``stop`` is set (or forever)."""
        try:
            stream = self._sd.InputStream(
                samplerate=SAMPLE_RATE,
                channels=1,
                dtype="float32",
                blocksize=self.block,
                device=self.device,
                callback=self._callback,
            )
        except Exception as exc:  # PortAudioError and ValueError for a bad device
            raise MicrophoneError(f"cannot open microphone {self.device or '(default)'}: {exc}") from None
        with stream:
            while stop is None or not stop.is_set():
                try:
                    yield self._q.get(timeout=0.1)
                except queue.Empty:
                    continue


def segmenter_from_config(cfg: PerceptionConfig) -> UtteranceSegmenter:
    """The endpointing settings of ``cfg`` as a segmenter."""
    return UtteranceSegmenter(
        end_silence_ms=cfg.end_silence_ms,
        min_speech_ms=cfg.min_speech_ms,
        max_utterance_s=cfg.max_utterance_s,
        margin_db=cfg.vad_margin_db,
    )


def barge_in_from_config(cfg: PerceptionConfig) -> BargeInDetector:
    """The barge-in settings of ``cfg`` as a detector."""
    return BargeInDetector(trigger_ms=cfg.barge_in_ms)


def utterances(
    source: Iterable[np.ndarray], segmenter: UtteranceSegmenter, *, timeout_s: float | None = None
) -> Iterator[Utterance]:
    """Yields utterances as the segmenter closes them; stops when the source ends or time runs out."""
    deadline = None if timeout_s is None else time.monotonic() + timeout_s
    for chunk in source:
        yield from segmenter.feed(chunk)
        if deadline is not None and time.monotonic() > deadline:
            break
    yield from segmenter.flush()


def watch_barge_in(
    source: Iterable[np.ndarray],
    detector: BargeInDetector,
    on_barge_in: Callable[[float], None],
    *,
    reference: Iterable[np.ndarray] | None = None,
    stop: threading.Event | None = None,
) -> bool:
    """Feeds microphone chunks (and the robot's playback chunks) to ``detector`` while a robot talks.

    Calls ``on_barge_in(seconds_into_robot_speech)`` once and returns True when the user barges in;
    returns False when the source ends or ``stop`` is set first.
    """
    detector.robot_started()
    refs = iter(reference) if reference is not None else None
    try:
        for chunk in source:
            if stop is not None and stop.is_set():
                return False
            ref = next(refs, None) if refs is not None else None
            if detector.feed(chunk, ref):
                on_barge_in(detector.triggered_s or 0.0)
                return True
        return False
    finally:
        detector.robot_stopped()


class SpeechInput:
    """One microphone for a whole conversation: user utterances out, barge-in on robot speech.

    While no robot talks, chunks go to the segmenter and finished utterances queue up for
    :meth:`next_utterance`. While a robot talks (between :meth:`robot_started` and
    :meth:`robot_stopped`) they go to the barge-in detector instead, so the robot's own voice never
    becomes a user utterance; when the detector fires, ``on_barge_in(agent)`` is called (the session
    stops that robot), the agent is remembered for :meth:`pop_interrupted` (the next observation notes
    it), and the last ``pre_roll_s`` of audio is handed to the segmenter so the interrupting words are
    transcribed from their start.

    Call :meth:`process` per chunk yourself, or :meth:`start` a thread that reads ``source``. In live
    use the robot's playback signal is not available, so the detector runs in its no-reference mode.

    Args:
        source: chunks of 16 kHz mono float32 (a :meth:`Microphone.chunks` iterator, or arrays in tests).
        segmenter: endpointing for user utterances.
        detector: barge-in detection while a robot talks.
        on_barge_in: called with the interrupted agent's name, from the reading thread.
        pre_roll_s: audio kept to replay into the segmenter after a barge-in.
        max_pending: finished utterances kept when nobody collects them (oldest dropped).
        barge_in: False ignores the microphone while a robot talks (no interruptions).
    """

    def __init__(
        self,
        source: Iterable[np.ndarray] | None,
        segmenter: UtteranceSegmenter,
        detector: BargeInDetector,
        *,
        on_barge_in: Callable[[str], None] | None = None,
        pre_roll_s: float = 0.5,
        max_pending: int = 8,
        barge_in: bool = True,
    ) -> None:
        self.source = source
        self.barge_in = barge_in
        self.segmenter = segmenter
        self.detector = detector
        self.on_barge_in = on_barge_in
        self._recent: deque[np.ndarray] = deque()
        self._recent_samples = 0
        self._pre_roll = int(pre_roll_s * SAMPLE_RATE)
        self._pending: queue.Queue[Utterance] = queue.Queue(maxsize=max_pending)
        self._lock = threading.Lock()
        self._speaking: str | None = None
        self._barged = False
        self._interrupted: list[str] = []
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.error: BaseException | None = None

    # -- robot side -----------------------------------------------------------------------------

    def robot_started(self, agent: str) -> None:
        """``agent``'s robot begins to speak."""
        with self._lock:
            self._speaking, self._barged = agent, False
            self.detector.robot_started()

    def robot_stopped(self, agent: str) -> None:
        """``agent``'s robot finished (or was stopped)."""
        with self._lock:
            if self._speaking == agent:
                self._speaking = None
                self.detector.robot_stopped()

    def pop_interrupted(self) -> tuple[str, ...]:
        """Agents interrupted since the last call (for ``Perception.observe(interrupted=...)``)."""
        with self._lock:
            out, self._interrupted = tuple(self._interrupted), []
        return out

    # -- audio side -----------------------------------------------------------------------------

    def _remember(self, chunk: np.ndarray) -> None:
        self._recent.append(chunk)
        self._recent_samples += chunk.size
        while self._recent and self._recent_samples - self._recent[0].size >= self._pre_roll:
            self._recent_samples -= self._recent.popleft().size

    def _queue(self, found: Iterable[Utterance]) -> None:
        for utt in found:
            if self._pending.full():
                self._pending.get_nowait()
            self._pending.put_nowait(utt)

    def process(self, chunk: np.ndarray) -> None:
        """Routes one microphone chunk (see the class docstring)."""
        chunk = np.asarray(chunk, dtype=np.float32)
        fired: str | None = None
        with self._lock:
            self._remember(chunk)
            if self._speaking is not None and not self._barged:
                if self.barge_in and self.detector.feed(chunk):
                    self._barged = True
                    fired = self._speaking
                    self._interrupted.append(fired)
                    # the words that interrupted started before the detector was sure: replay them
                    for c in self._recent:
                        self._queue(self.segmenter.feed(c))
            else:
                self._queue(self.segmenter.feed(chunk))
        if fired is not None and self.on_barge_in is not None:
            self.on_barge_in(fired)

    def next_utterance(self, timeout_s: float | None = None) -> Utterance | None:
        """The next finished user utterance, or None after ``timeout_s`` (or when the source ended)."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while True:
            wait = 0.05 if deadline is None else min(0.05, max(0.0, deadline - time.monotonic()))
            try:
                return self._pending.get(timeout=wait)
            except queue.Empty:
                pass
            ended = self._thread is not None and not self._thread.is_alive()
            if ended or (deadline is not None and time.monotonic() >= deadline):
                return None

    def _run(self) -> None:
        assert self.source is not None
        try:
            for chunk in self.source:
                if self._stop.is_set():
                    break
                self.process(chunk)
            with self._lock:
                self._queue(self.segmenter.flush())
        except BaseException as exc:  # surfaced to the caller through .error
            self.error = exc

    def start(self) -> SpeechInput:
        """Reads ``source`` in a daemon thread."""
        if self.source is None:
            raise ValueError("SpeechInput.start needs a source; call process() per chunk otherwise")
        self._thread = threading.Thread(target=self._run, name="speech-input", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stops the reading thread (after its current chunk)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)


def open_speech_input(cfg: PerceptionConfig, on_barge_in: Callable[[str], None] | None = None) -> SpeechInput:
    """The configured microphone as a started :class:`SpeechInput` (raises MicrophoneError)."""
    mic = Microphone(cfg.mic_device or None)
    return SpeechInput(
        mic.chunks(),
        segmenter_from_config(cfg),
        barge_in_from_config(cfg),
        on_barge_in=on_barge_in,
        barge_in=cfg.barge_in,
    ).start()
