"""Live microphone input: chunks from ``sounddevice``, cut into utterances, watched for barge-in.

The audio source is any iterable of float32 chunks, so everything here runs on arrays in tests and
on a real microphone through :class:`Microphone`. ``sounddevice`` (and its PortAudio library, Debian
package ``libportaudio2``) is imported only when a microphone is opened.
"""

from __future__ import annotations

import queue
import threading
import time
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
